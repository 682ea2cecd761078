# brach-drake: the two set-up commands are `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
OUT ?= out
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-latest lock lint firmware-test coverage browser qemu clean

# setup installs the pinned versions of requirements.lock (every package with its hashes), then the project
# itself without dependencies; `make lock` regenerates the lock from pyproject.toml's ranges.
$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet --require-hashes -r requirements.lock
	$(PY) -m pip install --quiet --no-deps -e .
	@echo "compiling the planner's kernels once (numba, cached for later processes) ..."
	$(PY) -c "from brach_drake.params import PAPER_ROBOT; from brach_drake.planning import plan_swing; [plan_swing(PAPER_ROBOT, 0.4, num_steps=20, discretization=d) for d in ('explicit_euler', 'semi_implicit_euler')]"
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	MPLBACKEND=Agg $(PY) diagrams/ladder.py --out $(OUT)

# the firmware's host tests, fuzzers and the STM32 build; installs the ARM toolchain with apt-get when it is
# missing (needs root or sudo; embedded/Makefile `toolchain`)
firmware-test:
	$(MAKE) -C embedded test

# gcov line coverage of the firmware core (embedded/build/coverage/summary.txt)
coverage:
	$(MAKE) -C embedded coverage

# Debian's chromium for the browser tests (tests/test_console_browser.py, tests/test_animation.py), like the toolchain.
browser:
	@test -x /usr/bin/chromium || { [ "$$(id -u)" = 0 ] || { echo "make browser: /usr/bin/chromium is missing; as root run: apt-get install -y chromium" >&2; exit 1; }; apt-get update -qq && apt-get install -y -qq chromium >/dev/null; }

# Debian's qemu-system-arm for the processor-in-the-loop tests (tests/test_pil*.py: the firmware's ARM build on an
# emulated Cortex-M4F), installed like chromium: as root, or through sudo when it needs no password.
qemu:
	@command -v qemu-system-arm >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then as=""; elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then as="sudo -n"; \
	  else echo "make qemu: qemu-system-arm is missing; as root run: apt-get install -y qemu-system-arm" >&2; exit 1; fi; \
	  $$as apt-get update -qq && $$as env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq qemu-system-arm >/dev/null; }

test: setup browser qemu
	$(MAKE) firmware-test
	$(PY) -m ruff check brach_drake diagrams tests benchmarks
	MPLBACKEND=Agg $(PY) -m pytest -n 2 --durations=15

# the API reference (Sphinx: the docstrings and docs/*.md) in out/docs/html (make test builds it in
# tests/test_docs.py); fails on any warning and on a
# broken cross-reference (-W -n); each LeafSystem's ports are read from a built instance (docs/_ext/ports.py)
.PHONY: docs
docs: setup
	MPLBACKEND=Agg $(PY) -m sphinx -b html -E -q -W --keep-going -n docs $(OUT)/docs/html

# the lock: every dependency (and the test extra) pinned with hashes, for Python 3.11, by pip-tools in a
# throw-away venv; commit requirements.lock with the change that needs it
LOCK_VENV := $(OUT)/lock-venv
lock:
	$(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install --quiet pip-tools
	$(LOCK_VENV)/bin/pip-compile --quiet --generate-hashes --allow-unsafe --strip-extras --extra test \
	  --no-emit-index-url --no-emit-find-links --output-file requirements.lock pyproject.toml

# the suite against the newest versions pyproject.toml's ranges allow (not the lock), in its own venv: run it
# before `make lock`, and whenever a new Drake is out
LATEST_VENV := $(OUT)/latest-venv
test-latest: browser qemu
	$(PYTHON) -m venv $(LATEST_VENV)
	$(LATEST_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST_VENV)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e '.[test]'
	$(LATEST_VENV)/bin/python -m pip list --format=freeze | grep -iE '^(drake|numpy|scipy|numba)=='
	$(MAKE) firmware-test
	MPLBACKEND=Agg $(LATEST_VENV)/bin/python -m pytest -n 2

lint: setup
	$(PY) -m ruff check brach_drake diagrams tests benchmarks

clean:
	rm -rf $(VENV) $(OUT) embedded/build

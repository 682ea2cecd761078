# brach-drake: the two set-up commands are `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
OUT ?= out
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint firmware-test coverage browser clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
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

test: setup browser
	$(MAKE) firmware-test
	$(PY) -m ruff check brach_drake diagrams tests benchmarks
	MPLBACKEND=Agg $(PY) -m pytest -n 2 --durations=15

lint: setup
	$(PY) -m ruff check brach_drake diagrams tests benchmarks

clean:
	rm -rf $(VENV) $(OUT) embedded/build

"""`make test` installs the ARM cross compiler with apt-get when it is missing (as root, or through sudo), and
says loudly when it cannot; the embedded `test` target runs `toolchain` first."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EMB = ROOT / "embedded"


def _make(*args: str, path_prefix: Path | None = None, cwd: Path = EMB) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("BD_NO_APT", None)
    env.pop("MAKEFLAGS", None)
    if path_prefix is not None:
        env["PATH"] = f"{path_prefix}:{env['PATH']}"
    return subprocess.run(
        ["make", "--no-print-directory", *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=120
    )


def test_a_missing_cross_compiler_is_installed_with_apt_get(tmp_path):
    """A stand-in apt-get (and sudo, for a non-root run) records what the toolchain target asks for."""
    log = tmp_path / "calls.log"
    for name, body in (
        ("apt-get", f'echo "apt-get $*" >> {log}'),
        ("sudo", f'echo "sudo $*" >> {log}; [ "$1" = -n ] && shift; exec "$@"'),
    ):
        exe = tmp_path / name
        exe.write_text(f"#!/bin/sh\n{body}\n")
        exe.chmod(0o755)
    r = _make("toolchain", "ARM_CC=no-such-arm-gcc", path_prefix=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    calls = log.read_text()
    assert "apt-get update" in calls
    assert "apt-get install -y -qq gcc-arm-none-eabi libnewlib-arm-none-eabi" in calls
    if os.getuid() != 0:
        assert "sudo -n" in calls


def test_without_apt_the_skip_is_loud():
    r = _make("toolchain", "ARM_CC=no-such-arm-gcc", "BD_NO_APT=1")
    assert r.returncode == 0 and "SKIPPING the cross-compiler install (needs root or sudo" in r.stdout


def test_make_test_runs_the_toolchain_target_first():
    """Top-level `make test` -> firmware-test -> `make -C embedded test`, which depends on `toolchain`."""
    r = _make("-n", "test", cwd=ROOT)
    assert "make -C embedded test" in r.stdout or "$(MAKE) -C embedded test" in r.stdout, r.stdout[-2000:]
    r = _make("-n", "test", "ARM_CC=no-such-arm-gcc")
    assert "apt-get install -y -qq gcc-arm-none-eabi" in r.stdout, r.stdout[-3000:]

"""The package as a new user gets it: the wheel built from a clean copy of the checkout (no setuptools
deprecation warning), installed into a fresh venv outside the repo, and ``brach-drake plan``, ``swing``,
``hil`` and ``pil`` run from a directory outside the repo, with the models and the firmware sources the wheel
carries.

The venv holds only the wheel; the heavy dependencies (Drake, numpy, numba, ...) come from the shared venv's
site-packages through a ``.pth`` path entry, which adds the directory to ``sys.path`` without running that
directory's own ``.pth`` files (so the shared venv's editable install of the checkout stays out)."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from brach_drake import resources
from brach_drake.params import PAPER_ROBOT

ROOT = Path(__file__).resolve().parents[1]
CHECKOUT_ONLY_ENV = ("PYTHONPATH", "BD_EMBEDDED_DIR", "BD_SIL_FIRMWARE", resources.BUILD_DIR_ENV)
"""Variables that would point the installed package back at the checkout (or at prebuilt firmware)."""


def _clean_copy(dest: Path) -> Path:
    """The checkout's tracked and untracked-but-not-ignored files (what a fresh clone plus the work in
    progress holds), without build outputs, copied to ``dest``."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, check=True).stdout.decode().split("\0")
    for rel in filter(None, listed):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dest / rel)
    return dest


def _install(base: Path) -> None:
    """Build the wheel from a clean copy of the checkout, install it into a fresh venv; all under ``base``."""
    source, wheels, venv_dir = base / "src", base / "wheels", base / "venv"
    _clean_copy(source)
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "-w", str(wheels), "."],
                           cwd=source, capture_output=True, text=True, timeout=600)
    log = build.stdout + build.stderr
    assert build.returncode == 0, log[-3000:]
    assert "running build_py" in log and "setuptools" in log  # setuptools' own output is in the log
    assert "deprecat" not in log.lower(), [line for line in log.splitlines() if "eprecat" in line]
    (wheel,) = wheels.glob("brach_drake-*.whl")

    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv_dir)], check=True, timeout=120,
                   env=_environment(base))
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(venv_dir / "bin" / "python"),
                              "install", "--no-deps", "--no-index", str(wheel)],
                             capture_output=True, text=True, timeout=300, env=_environment(base))
    assert install.returncode == 0 and "Successfully installed brach-drake" in install.stdout, install.stdout
    purelib = venv_dir / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    assert purelib.is_dir()
    shared = Path(sysconfig.get_paths()["purelib"]).resolve()  # this interpreter's: Drake, numpy, numba, ...
    (purelib / "_shared_dependencies.pth").write_text(f"{shared}\n")
    (base / "cwd").mkdir()


def _environment(base: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in CHECKOUT_ONLY_ENV}
    env.update(XDG_CACHE_HOME=str(base / "cache"), MPLBACKEND="Agg")
    return env


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> dict:
    """The wheel installed into a fresh venv outside the repo: the venv's python, its environment and a
    working directory outside the repo. Parallel test workers (pytest-xdist) share one install: the first
    builds it under a lock in the session's temporary directory, the others wait for it."""
    session = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        session = session.parent  # the session's directory, shared by its workers
    base = session / "wheel-install"
    assert not base.resolve().is_relative_to(ROOT)
    with open(session / "wheel-install.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if not (base / "ready").is_file():
            shutil.rmtree(base, ignore_errors=True)  # a failed attempt's remains
            base.mkdir()
            _install(base)
            (base / "ready").touch()
    venv_dir = base / "venv"
    return {"python": venv_dir / "bin" / "python", "bin": venv_dir / "bin", "env": _environment(base),
            "cwd": base / "cwd", "venv": venv_dir, "cache": base / "cache"}


def _run(venv: dict, *argv: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in argv], cwd=venv["cwd"], env=venv["env"], capture_output=True,
                          text=True, timeout=timeout)


def test_the_installed_package_is_the_wheel_with_its_data(venv):
    r = _run(venv, venv["python"], "-c",
             "import json, brach_drake, brach_drake.sdf as s, brach_drake.resources as r;"
             "print(json.dumps([brach_drake.__file__, str(s.SDF_DIR), str(r.source_dir('embedded'))]))")
    assert r.returncode == 0, r.stderr[-2000:]
    package, sdf_dir, embedded = map(Path, json.loads(r.stdout))
    assert package.is_relative_to(venv["venv"]) and not package.resolve().is_relative_to(ROOT)
    assert sdf_dir == package.parent / "_sdf" and embedded == package.parent / "_embedded"
    for model in resources.PACKAGED_SOURCES["sdf"]:
        assert (sdf_dir / model).read_text() == (ROOT / "sdf" / model).read_text()
    for entry in resources.PACKAGED_SOURCES["embedded"]:
        assert (embedded / entry).exists(), entry
    assert not (embedded / "build").exists()
    tracked = subprocess.run(["git", "ls-files", "brach_drake"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.split()
    data = [Path(f).relative_to("brach_drake") for f in tracked if not f.endswith(".py")]
    assert data and [f for f in data if not (package.parent / f).is_file()] == []  # identify's excitation


def test_brach_drake_plan_swing_then_hil_from_outside_the_repo(venv):
    """One test, as a user would run them: the later commands reuse the planner's compiled kernels (numba's
    cache in the installed package) instead of compiling them in parallel with the first."""
    r = _run(venv, venv["bin"] / "brach-drake", "plan", "--spacing", "0.4", "--json", "--out", "plans")
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout)
    assert out["converged"] and out["final_hand_error_m"] < 0.01
    assert out["final_cost"] < 0.01 * out["initial_cost"]
    assert (venv["cwd"] / out["plan"]).is_file() and Path(out["plan"]).parent == Path("plans")

    r = _run(venv, venv["bin"] / "brach-drake", "swing", "--spacing", "0.3", "--json")
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout)
    assert out["caught"] and out["robot"] == PAPER_ROBOT.name and out["controller"] == "pid_iol"
    assert out["final_hand_error_m"] < 0.01
    assert 0 < out["peak_torque_nm"] <= PAPER_ROBOT.motor.continuous_torque_nm + 1e-9

    r = _run(venv, venv["bin"] / "brach-drake", "hil", "--json")
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["caught"] and out["final_hand_error_m"] < 0.02
    assert out["max_joint_difference_rad"] < 1e-3  # the firmware (float32) against the Python controller
    assert out["frames_dropped"] == 0 and out["crc_errors"] == 0
    built = list(venv["cache"].glob("brach_drake/embedded-*/build/host/brach_fw_sil"))
    assert len(built) == 1  # built from the wheel's sources, in the user cache dir, not in site-packages
    assert not list(venv["venv"].rglob("brach_fw_sil"))


def test_the_installed_firmware_sources_are_mirrored_where_bd_build_dir_says(venv, tmp_path):
    """$BD_BUILD_DIR, when set, is the installed package's writable copy of its firmware sources."""
    build_dir = tmp_path / "fw"
    env = {**venv["env"], resources.BUILD_DIR_ENV: str(build_dir)}
    r = subprocess.run([str(venv["python"]), "-c", "from brach_drake.hardware.bridge import embedded_dir;"
                        "print(embedded_dir())"], cwd=venv["cwd"], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert Path(r.stdout.strip()) == build_dir
    assert (build_dir / "Makefile").read_text() == (ROOT / "embedded" / "Makefile").read_text()
    assert sorted(p.name for p in build_dir.iterdir()) == sorted(resources.PACKAGED_SOURCES["embedded"])
    # every source and header of the SIL and PIL builds is there (make stops at a missing prerequisite)
    for target, output in (("sil", "-o build/host/brach_fw_sil"), ("pil", "-o build/pil/brach_fw_pil.elf")):
        dry = subprocess.run(["make", "-C", str(build_dir), "-n", "--no-print-directory", target],
                             capture_output=True, text=True, timeout=60)
        assert dry.returncode == 0 and output in dry.stdout, dry.stderr[-2000:]


@pytest.mark.parametrize("present, missing, target", [
    ("arm-none-eabi-gcc", "qemu-system-arm", "qemu"), ("qemu-system-arm", "arm-none-eabi-gcc", "toolchain")])
def test_brach_drake_pil_without_a_tool_says_how_to_install_it(venv, tmp_path, present, missing, target):
    """The installed pil needs QEMU and the ARM toolchain besides the firmware sources the wheel carries: a
    missing one is one line naming it and its install target, exit 2, before any work."""
    tools = tmp_path / "bin"
    tools.mkdir()
    (tools / present).write_text("#!/bin/sh\nexit 1\n")  # a stand-in, only looked up
    (tools / present).chmod(0o755)
    r = subprocess.run([str(venv["bin"] / "brach-drake"), "pil", "--json"], cwd=venv["cwd"],
                       env={**venv["env"], "PATH": str(tools)}, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == "", r.stderr[-2000:]
    assert r.stderr.strip().splitlines() == [
        f"brach-drake pil: error: {missing} is not on PATH: `make -C embedded {target}` installs it "
        "(root or sudo)"]


def test_the_brach_drake_script_names_a_bad_flag(venv):
    r = _run(venv, venv["bin"] / "brach-drake", "hil", "--alpha", "nan")
    assert r.returncode == 2 and "brach-drake hil: error: argument --alpha" in r.stderr
    r = _run(venv, venv["bin"] / "brach-drake", "--help")
    assert r.returncode == 0 and all(name in r.stdout for name in ("plan", "hil", "study", "console"))


def test_the_build_mirror_copies_only_what_changed_and_keeps_the_build(tmp_path):
    """:func:`resources.sync_tree`, the installed firmware sources' writable mirror."""
    src, dest = tmp_path / "src", tmp_path / "dest"
    (src / "firmware").mkdir(parents=True)
    (src / "Makefile").write_text("all:\n")
    (src / "firmware" / "a.c").write_text("int a;\n")
    (src / "firmware" / "a.o").write_text("object")  # a build output is never mirrored
    resources.sync_tree(src, dest)
    assert (dest / "firmware" / "a.c").read_text() == "int a;\n" and not (dest / "firmware" / "a.o").exists()
    (dest / "build").mkdir()
    (dest / "build" / "fw").write_text("binary")
    (dest / "stale.c").write_text("gone from the package")
    os.utime(dest / "Makefile", (1, 1))
    (src / "firmware" / "a.c").write_text("int b;\n")
    resources.sync_tree(src, dest)
    assert (dest / "firmware" / "a.c").read_text() == "int b;\n"  # changed: copied
    assert (dest / "Makefile").stat().st_mtime == 1  # unchanged: untouched, so make rebuilds nothing for it
    assert (dest / "build" / "fw").read_text() == "binary" and not (dest / "stale.c").exists()

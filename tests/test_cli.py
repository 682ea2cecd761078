"""The shared flag validation: ranges, non-finite values, output paths, and the exit codes of cli.run."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from brach_drake import cli


def _parser():
    ap = argparse.ArgumentParser(prog="prog")
    ap.add_argument("--duration", type=cli.real(0.05, 10.0))
    ap.add_argument("--limit", type=cli.real(0.0, None, lo_open=True))
    ap.add_argument("--n", type=cli.integer(1, 100))
    ap.add_argument("--spacings", type=cli.real_list(0.0, 2.0, lo_open=True))
    ap.add_argument("--out", type=cli.out_dir)
    ap.add_argument("--seeds", type=cli.seed_range)
    ap.add_argument("--controllers", type=cli.names(("pid", "mpc")))
    return ap


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["--duration", "nan"], "argument --duration: 'nan' is not finite"),
        (["--duration", "inf"], "argument --duration: 'inf' is not finite"),
        (["--duration", "1e-6"], "argument --duration: 1e-06 is out of range: must be a finite number in"),
        (["--duration", "1e12"], "[0.05, 10]"),
        (["--duration", "abc"], "'abc' is not a number"),
        (["--limit", "0"], "argument --limit: 0 is out of range: must be a finite number in (0, inf)"),
        (["--n", "0"], "argument --n: 0 is out of range: must be a finite integer in [1, 100]"),
        (["--n", "2.5"], "'2.5' is not an integer"),
        (["--spacings", "0.3,,0.4"], "expected comma-separated numbers"),
        (["--spacings", "0.3,nan"], "item 'nan'"),
        (["--seeds", "5:5"], "argument --seeds: '5:5': expected A:B with integers 0 <= A < B"),
        (["--seeds=-1:3"], "expected A:B"),
        (["--seeds", "0:2.5"], "expected A:B"),
        (["--controllers", "pid,lqr"], "need distinct names from pid, mpc (unknown: lqr)"),
        (["--controllers", "pid,pid"], "need distinct names from pid, mpc"),
        (["--controllers", ","], "need distinct names"),
    ],
)
def test_bad_values_name_the_flag_and_the_range(argv, fragment, capsys):
    with pytest.raises(SystemExit) as exc:
        _parser().parse_args(argv)
    assert exc.value.code == cli.EXIT_USAGE
    assert fragment in capsys.readouterr().err


def test_good_values_parse():
    argv = ["--duration", "0.66", "--limit", "1.2", "--n", "3", "--spacings", "0.3, 0.4"]
    args = _parser().parse_args(argv)
    assert (args.duration, args.limit, args.n, args.spacings) == (0.66, 1.2, 3, (0.3, 0.4))


def test_out_dir_rejects_an_existing_file_before_any_work(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("keep me")
    with pytest.raises(SystemExit):
        _parser().parse_args(["--out", str(f)])
    assert "is an existing file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _parser().parse_args(["--out", str(f / "sub")])
    assert f.read_text() == "keep me"
    assert _parser().parse_args(["--out", str(tmp_path / "new" / "dir")]).out == tmp_path / "new" / "dir"


def _run_script(body: str) -> subprocess.CompletedProcess:
    code = f"from brach_drake import cli\ndef main():\n    {body}\ncli.run(main, prog='demo')\n"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


def test_run_turns_value_error_into_exit_2_without_traceback():
    r = _run_script("raise ValueError('bar out of reach: spacing 3 m > 2 L')")
    assert r.returncode == 2
    assert r.stderr.strip() == "demo: error: bar out of reach: spacing 3 m > 2 L"
    assert "Traceback" not in r.stderr


def test_run_exit_codes_follow_main():
    assert _run_script("return 1").returncode == 1
    assert _run_script("return {'converged': True}").returncode == 0
    r = _run_script("raise KeyboardInterrupt")
    assert (r.returncode, "Traceback" in r.stderr) == (130, False)


def test_seed_ranges_and_name_lists_parse():
    args = _parser().parse_args(["--seeds", "3:7", "--controllers", "mpc, pid"])
    assert args.seeds == range(3, 7) and args.controllers == ("mpc", "pid")


# ``brach-drake <command>`` (brach_drake/commands): the dispatcher and the scripts that wrap its commands


def _dispatch(argv, capsys):
    from brach_drake.commands import main

    with pytest.raises(SystemExit) as e:
        main(argv)
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def test_brach_drake_help_lists_every_command(capsys):
    from brach_drake.commands import COMMANDS

    code, out, _ = _dispatch(["--help"], capsys)
    assert code == 0 and "usage: brach-drake" in out
    listed = [line.split()[0] for line in out.split("commands:\n")[1].splitlines() if line.startswith("  ")]
    assert listed == list(COMMANDS)
    issue_24 = {"plan", "swing", "ladder", "study", "campaign", "hil", "pil", "console", "identify"}
    assert issue_24 <= set(listed)
    code, _, err = _dispatch([], capsys)
    assert code == 2 and "usage: brach-drake" in err


def test_a_command_shows_its_scripts_flags_and_names_a_bad_one(capsys):
    code, out, _ = _dispatch(["plan", "--help"], capsys)
    assert code == 0 and out.startswith("usage: brach-drake plan")
    assert "--spacing" in out and "--torque-limit" in out and "--json" in out
    code, _, err = _dispatch(["hil", "--alpha", "1.5"], capsys)
    assert code == 2 and "brach-drake hil: error: argument --alpha" in err and "Traceback" not in err
    code, _, err = _dispatch(["study", "--no-such-flag"], capsys)
    assert code == 2 and "unrecognized arguments: --no-such-flag" in err
    assert sys.argv[0] != "brach-drake study"  # the command's prog does not outlive it


def test_an_unknown_command_and_a_checkout_only_command_are_usage_errors(capsys):
    from brach_drake.commands import COMMANDS

    code, _, err = _dispatch(["bogus"], capsys)
    assert code == 2 and "invalid choice: 'bogus'" in err
    for name, command in COMMANDS.items():
        if command.module is None:
            code, _, err = _dispatch([name, "--json"], capsys)
            assert code == 2 and f"run {command.script} from a checkout" in err, name


def test_each_moved_script_is_a_wrapper_of_its_command():
    """The diagrams/ script runs the command's own main (same flags), and exists for every command."""
    import importlib
    from importlib import util
    from pathlib import Path

    from brach_drake.commands import COMMANDS

    root = Path(__file__).resolve().parents[1]
    for name, command in COMMANDS.items():
        path = root / command.script
        assert path.is_file(), path
        if command.module is None:
            continue
        spec = util.spec_from_file_location(f"wrapper_{command.module}", path)
        script = util.module_from_spec(spec)
        spec.loader.exec_module(script)
        assert script.main is importlib.import_module(f"brach_drake.commands.{command.module}").main, name


@pytest.mark.parametrize("missing", ["make", "gcc"])
def test_hil_without_a_build_tool_exits_2_naming_it(tmp_path, missing):
    """From an installed package the SIL firmware is built on first use: a missing tool is one line, exit 2,
    before any planning."""
    import os

    tools = tmp_path / "bin"
    tools.mkdir()
    for name in {"make", "gcc"} - {missing}:  # stand-ins, only looked up
        (tools / name).write_text("#!/bin/sh\nexit 1\n")
        (tools / name).chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k not in ("BD_SIL_FIRMWARE", "CC")}
    entry_point = "from brach_drake.commands import main; main()"  # what the brach-drake script runs
    r = subprocess.run([sys.executable, "-c", entry_point, "hil", "--json"], capture_output=True,
                       text=True, timeout=120, env={**env, "PATH": str(tools)})
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [
        f"brach-drake hil: error: {missing} is not on PATH: the software-in-the-loop firmware is built "
        "with it (e.g. apt-get install make gcc)"], r.stderr

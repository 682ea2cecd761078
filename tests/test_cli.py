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
    """The diagrams/ script runs the command's own main (same flags), and exists for every command: read
    from its syntax tree (the script is not imported): it imports ``main`` from its command's module, calls
    it through ``cli.run`` under ``__main__`` (the campaign's script with its own results file), and does
    nothing else."""
    import ast
    from pathlib import Path

    from brach_drake.commands import COMMANDS

    allowed = {("__future__", "annotations"), ("pathlib", "Path"), ("brach_drake", "cli")}
    root = Path(__file__).resolve().parents[1]
    for name, command in COMMANDS.items():
        path = root / command.script
        assert path.is_file(), path
        if command.module is None:
            continue
        body = [n for n in ast.parse(path.read_text()).body if not isinstance(n, ast.Expr)]  # no docstring
        imported = {(n.module, a.name) for n in body if isinstance(n, ast.ImportFrom) for a in n.names}
        own = (f"brach_drake.commands.{command.module}", "main")
        assert own in imported and imported - {own} <= allowed, (name, imported)
        (guard,) = [n for n in body if isinstance(n, ast.If)]
        assert ast.unparse(guard.test) == "__name__ == '__main__'", name
        (run,) = guard.body
        call = ast.unparse(run)
        assert call.startswith("cli.run(") and "main" in call, (name, call)
        others = [n for n in body if not isinstance(n, ast.ImportFrom | ast.If | ast.Assign)]
        assert not others, (name, [ast.unparse(n) for n in others])


def test_a_wrapper_script_runs_as_its_command():
    """One wrapper run as users run it (``python diagrams/plan_swing.py``): the command's usage and its
    flag check."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "diagrams" / "plan_swing.py"
    argv = [sys.executable, str(script), "--spacing", "-1"]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "argument --spacing" in r.stderr and "Traceback" not in r.stderr, r.stderr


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


# --robot FILE (brach_drake.scripts.add_robot_argument): an identified robot's parameter file


def _reweighed_robot(tmp_path):
    """The paper's robot with arms 20 % heavier and a body 20 % lighter (inertias scaled with the masses),
    written as a robot file; returns (robot, path)."""
    from dataclasses import replace

    from brach_drake.identify.robot_file import load_robot, save_robot
    from brach_drake.params import PAPER_ROBOT as P

    robot = replace(P, name="reweighed", arm_mass_kg=1.2 * P.arm_mass_kg,
                    arm_inertia_inplane_kgm2=1.2 * P.arm_inertia_inplane_kgm2,
                    arm_inertia_axial_kgm2=1.2 * P.arm_inertia_axial_kgm2, body_mass_kg=0.8 * P.body_mass_kg,
                    body_inertia_inplane_kgm2=0.8 * P.body_inertia_inplane_kgm2,
                    body_inertia_axial_kgm2=0.8 * P.body_inertia_axial_kgm2)
    path = save_robot(tmp_path / "robot.json", robot)
    assert load_robot(path) == robot and load_robot(path).name == "reweighed"
    return robot, path


def test_plan_with_a_robot_file_plans_for_that_robot(tmp_path, capsys):
    """The saved plan is made for the file's robot: it records that robot, its knots obey that robot's
    dynamics (Drake's MultibodyPlant, not the planner's kernels) and not the paper robot's, and the hand
    reaches the bar on that robot."""
    import json

    import numpy as np

    from brach_drake.model import SwingModel
    from brach_drake.params import PAPER_ROBOT
    from brach_drake.planning import SwingPlan

    robot, path = _reweighed_robot(tmp_path)
    code, out, err = _dispatch(["plan", "--spacing", "0.4", "--robot", str(path), "--out", str(tmp_path),
                                "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["robot"] == "reweighed" and summary["converged"]
    plan = SwingPlan.load(summary["plan"], params=robot)
    assert plan.params == robot
    with pytest.raises(ValueError):  # a plan for another robot than the paper's
        SwingPlan.load(summary["plan"], params=PAPER_ROBOT)
    dt = np.diff(plan.t)

    def euler_residual(params) -> float:  # the plan's explicit Euler step (paper eq. 3) on that robot
        model = SwingModel(params)
        steps = [plan.x[k] + dt[k] * model.dynamics(plan.x[k], plan.u[k]) for k in range(0, len(plan.u), 10)]
        return float(np.abs(np.array(steps) - plan.x[1::10][: len(steps)]).max())

    assert euler_residual(robot) < 1e-8 < 1e-4 < euler_residual(PAPER_ROBOT)
    hand = SwingModel(robot).hand_position(plan.x[-1, :3])
    assert np.linalg.norm(hand - [0.4, 0.0]) < robot.capture_radius_m
    assert summary["final_hand_error_m"] == pytest.approx(float(np.linalg.norm(hand - [0.4, 0.0])), abs=1e-9)


def test_swing_with_a_robot_file_plans_simulates_and_controls_that_robot(tmp_path, capsys, monkeypatch):
    """swing --robot: the plan, the plant and the controllers' model are the file's robot, and it catches."""
    import json

    from brach_drake.commands import swing
    from brach_drake.model import free_fall_time
    from brach_drake.params import PAPER_ROBOT

    robot, path = _reweighed_robot(tmp_path)
    seen = []

    def spy(params, plan, options):
        seen.append((params, plan.params))
        return simulate(params, plan, options)

    simulate = swing.simulate_tracked_swing
    monkeypatch.setattr(swing, "simulate_tracked_swing", spy)
    code, out, err = _dispatch(["swing", "--spacing", "0.3", "--robot", str(path), "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert seen == [(robot, robot)] and summary["robot"] == "reweighed" and summary["caught"]
    assert summary["final_hand_error_m"] <= robot.capture_radius_m
    assert summary["peak_torque_nm"] <= robot.motor.continuous_torque_nm + 1e-9  # the robot's motor limit
    assert summary["duration_s"] == pytest.approx(2 * free_fall_time(robot, 0.3), rel=1e-6)
    assert abs(summary["duration_s"] - 2 * free_fall_time(PAPER_ROBOT, 0.3)) > 1e-3  # another robot's T


def _bad_robot_files(tmp_path):
    """(file, fragment of the error) for robot files that must be refused at the parse."""
    import json

    from brach_drake.identify.robot_file import robot_document
    from brach_drake.params import PAPER_ROBOT

    doc = robot_document(PAPER_ROBOT)
    negative, unknown = json.loads(json.dumps(doc)), json.loads(json.dumps(doc))
    negative["robot"]["arm_mass_kg"] = -0.1
    unknown["robot"]["arm_mass"] = 0.3
    files = {"negative.json": json.dumps(negative), "unknown.json": json.dumps(unknown), "text.json": "{",
             "version.json": json.dumps({**doc, "version": 99})}
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    return [
        (tmp_path / "missing.json", "missing.json' does not exist or is not a file"),
        (tmp_path / "negative.json", "robot: RobotParams.arm_mass_kg = -0.1: must be a finite number > 0"),
        (tmp_path / "unknown.json", "unknown field(s) arm_mass; allowed:"),
        (tmp_path / "text.json", "text.json: not JSON"),
        (tmp_path / "version.json", "version 99; this reader reads 'brach_drake.robot' version 1"),
    ]


@pytest.mark.parametrize("command, argv", [
    ("plan", []), ("swing", ["--spacing", "0.3"]), ("ladder", ["--no-html"]), ("console", ["--sil"]),
    ("hil", []), ("pil", []), ("free-swing", []),
])
def test_a_bad_robot_file_is_refused_at_the_parse_naming_the_file_and_field(tmp_path, capsys, command, argv):
    for path, fragment in _bad_robot_files(tmp_path):
        out = tmp_path / "never"
        to_out = ["--out", str(out)] if command in ("plan", "ladder", "console", "free-swing") else []
        code, stdout, err = _dispatch([command, *argv, *to_out, "--robot", str(path), "--json"], capsys)
        assert code == 2 and stdout == "" and "Traceback" not in err, (path, err)
        assert f"brach-drake {command}: error: argument --robot: " in err and fragment in err, (path, err)
        assert not out.exists()


def test_free_swing_takes_a_robot_by_name_or_a_robot_file(tmp_path, capsys):
    from brach_drake.params import DISTURBANCE_ROBOT, DISTURBANCE_SPACING_M, PAPER_ROBOT
    from brach_drake.scripts import free_swing_args

    robot, path = _reweighed_robot(tmp_path)
    args = free_swing_args(["--robot", str(path)])
    assert args.robot == robot and args.robot.name == "reweighed" and args.spacing == 0.4
    assert free_swing_args([]).robot is PAPER_ROBOT
    args = free_swing_args(["--robot", "disturbance"])
    assert args.robot is DISTURBANCE_ROBOT and args.spacing == DISTURBANCE_SPACING_M
    with pytest.raises(SystemExit):
        free_swing_args(["--robot", "papr"])
    err = capsys.readouterr().err
    assert "argument --robot: 'papr' does not exist or is not a file" in err
    assert "(or a robot by name: disturbance, paper)" in err


@pytest.fixture(scope="module")
def robot_plans(tmp_path_factory):
    """The reweighed robot's file, and saved 0.4 m plans for it and for the paper's robot."""
    from brach_drake.params import PAPER_ROBOT
    from brach_drake.planning import plan_swing

    d = tmp_path_factory.mktemp("robot_plans")
    robot, path = _reweighed_robot(d)
    limit = PAPER_ROBOT.motor.continuous_torque_nm
    plan_swing(robot, 0.4, torque_limit_nm=limit).save(d / "reweighed")
    plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=limit).save(d / "paper")
    return {"robot": robot, "file": path, "reweighed": d / "reweighed.npz", "paper": d / "paper.npz"}


def test_hil_and_console_refuse_a_plan_for_another_robot_than_the_robot_file(robot_plans, tmp_path, capsys):
    for command in (["hil"], ["console", "--sil", "--out", str(tmp_path / "never")]):
        code, out, err = _dispatch([*command, "--plan", str(robot_plans["paper"]), "--robot",
                                    str(robot_plans["file"]), "--json"], capsys)
        assert code == 2 and out == "" and "Traceback" not in err, err
        assert "argument --plan: " in err and "another robot" in err and "arm_mass_kg" in err, err
    assert not (tmp_path / "never").exists()


def test_hil_runs_the_robot_file_on_the_firmware(robot_plans, capsys):
    """hil --robot with a plan for that robot: the MCU is told the robot (HELLO) and accepts the plan for it
    (it refuses a plan for another robot than HELLO's), the plant and the Python controller run it, and the
    firmware's run matches the Python one on that robot."""
    import json

    code, out, err = _dispatch(["hil", "--plan", str(robot_plans["reweighed"]), "--robot",
                                str(robot_plans["file"]), "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["robot"] == "reweighed" and summary["caught"] and summary["faults"] == [], summary
    assert summary["max_joint_difference_rad"] < 1e-3  # the firmware (float32) against the Python controller
    assert summary["final_hand_error_m"] < robot_plans["robot"].capture_radius_m


class _Reached(Exception):
    """Raised by a stand-in for a command's first heavy call, once it has recorded its robot."""


@pytest.mark.parametrize("command, argv, module, replaced", [
    ("ladder", ["--no-html"], "ladder", ("plan_ladder",)),
    ("ladder", ["--no-html", "--continuous"], "ladder", ("plan_continuous",)),
    ("pil", [], "pil", ("plan_swing",)),
    ("console", ["--sil"], "console", ("ConsoleApp.sil",)),
    ("console", ["--port", "/dev/null"], "console", ("ConsoleApp.serial",)),
])
def test_the_robot_file_reaches_the_library(tmp_path, monkeypatch, command, argv, module, replaced):
    """--robot's RobotParams is what the command hands the planner / the console (wiring only: the heavy
    call is replaced by a stand-in that records the robot and stops)."""
    import importlib

    robot, path = _reweighed_robot(tmp_path)
    mod = importlib.import_module(f"brach_drake.commands.{module}")
    seen = []

    def stand_in(*args, **kwargs):
        seen.append(kwargs["params"] if "params" in kwargs else args[0])
        raise _Reached

    (name,) = replaced
    if "." in name:  # a class's constructor: a stand-in class with that one method
        cls, method = name.split(".")
        monkeypatch.setattr(mod, cls, type(cls, (), {method: staticmethod(stand_in)}))
    else:
        monkeypatch.setattr(mod, name, stand_in)
    if command == "pil":
        monkeypatch.setattr(mod, "missing_tool", lambda: None)  # QEMU and the toolchain need not be here
    out = ["--out", str(tmp_path / "out")] if command in ("ladder", "console") else []
    with pytest.raises(_Reached):
        mod.main([*argv, *out, "--robot", str(path)])
    assert seen == [robot] and seen[0].name == "reweighed"


def test_integer_list_parses_and_refuses_by_item():
    import argparse

    from brach_drake import cli

    parse = cli.integer_list(1, 100)
    assert parse("1, 3") == (1, 3)
    for text, message in (("1,,3", "expected comma-separated integers"), ("1,x", "item 'x'"),
                          ("0", "item '0'")):
        with pytest.raises(argparse.ArgumentTypeError, match=message):
            parse(text)

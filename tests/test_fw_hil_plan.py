"""``brach-drake hil`` (diagrams/hil.py) --plan refuses a plan made for another robot than the one it
runs (exit 2, before any work), unless --allow-robot-mismatch; its flags are checked before any work too."""

from __future__ import annotations

from dataclasses import replace

import pytest

from brach_drake.commands import hil as hil_command
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing


@pytest.fixture
def hil(monkeypatch):
    mod = hil_command  # diagrams/hil.py is this command (tests/test_cli.py reads every wrapper's syntax tree)
    ran = []

    def fake_run_hil(plan, *args, **kwargs):  # stands in for the firmware run (test_hardware_interface.py)
        ran.append((plan, kwargs))
        raise SystemExit(99)

    monkeypatch.setattr(hil_command, "run_hil", fake_run_hil)  # the script's main is the command's
    return mod, ran


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    d = tmp_path_factory.mktemp("plans")
    long_arms = replace(PAPER_ROBOT, arm_length_m=0.36)
    out = {}
    for name, robot in (("long_arms", long_arms), ("paper", PAPER_ROBOT)):
        plan_swing(robot, 0.4).save(d / name)
        out[name] = d / f"{name}.npz"
    return out


def test_a_plan_for_longer_arms_is_refused_with_exit_2(hil, plans, capsys):
    mod, ran = hil
    with pytest.raises(SystemExit) as e:
        mod.main(["--plan", str(plans["long_arms"])])
    assert e.value.code == 2 and not ran
    err = capsys.readouterr().err
    assert "argument --plan" in err and "arm_length_m" in err and "0.36" in err
    assert "--allow-robot-mismatch" in err and "Traceback" not in err


def test_allow_robot_mismatch_runs_it_tagged_as_the_run_robot(hil, plans):
    mod, ran = hil
    with pytest.raises(SystemExit) as e:
        mod.main(["--plan", str(plans["long_arms"]), "--allow-robot-mismatch"])
    assert e.value.code == 99 and len(ran) == 1
    plan, kwargs = ran[0]
    assert plan.params.arm_length_m == 0.36 and kwargs == {"allow_robot_mismatch": True}


def test_a_plan_for_the_run_robot_runs(hil, plans):
    mod, ran = hil
    with pytest.raises(SystemExit) as e:
        mod.main(["--plan", str(plans["paper"])])
    assert e.value.code == 99 and ran[0][1] == {"allow_robot_mismatch": False}


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--plan", "no/such/plan.npz"], "--plan"),
        (["--alpha", "1.5"], "--alpha"),
        (["--catch-lead", "0.6"], "--catch-lead"),
        (["--duration", "nan"], "--duration"),
        (["--spacing", "-0.4"], "--spacing"),
    ],
)
def test_bad_flags_are_usage_errors_before_any_work(hil, capsys, argv, flag):
    mod, ran = hil
    with pytest.raises(SystemExit) as e:
        mod.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and not ran and f"argument {flag}" in err and "Traceback" not in err

"""diagrams/hil.py --plan refuses a plan made for another robot than the one it runs (exit 2, before any
work), unless --allow-robot-mismatch."""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import pytest

from brach_drake.params import PAPER_ROBOT

HIL = Path(__file__).resolve().parents[1] / "diagrams" / "hil.py"


@pytest.fixture
def hil(monkeypatch):
    spec = importlib.util.spec_from_file_location("hil_script", HIL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ran = []

    def fake_run_hil(plan, *args, **kwargs):  # stands in for the minutes-long firmware run
        ran.append(kwargs)
        raise SystemExit(99)

    monkeypatch.setattr(mod, "run_hil", fake_run_hil)
    return mod, ran


def _plan_for(params):
    return SimpleNamespace(params=params)


def test_a_plan_for_longer_arms_is_refused_with_exit_2(hil, monkeypatch, capsys):
    mod, ran = hil
    long_arms = replace(PAPER_ROBOT, arm_length_m=0.36)
    monkeypatch.setattr(mod.SwingPlan, "load", staticmethod(lambda path: _plan_for(long_arms)))
    with pytest.raises(SystemExit) as e:
        mod.main(["--plan", "plan.npz"])
    assert e.value.code == 2 and not ran
    err = capsys.readouterr().err
    assert "argument --plan" in err and "arm_length_m 0.36 (run: 0.3098)" in err
    assert "--allow-robot-mismatch" in err and "Traceback" not in err


def test_allow_robot_mismatch_runs_it_tagged_as_the_run_robot(hil, monkeypatch):
    mod, ran = hil
    long_arms = replace(PAPER_ROBOT, arm_length_m=0.36)
    monkeypatch.setattr(mod.SwingPlan, "load", staticmethod(lambda path: _plan_for(long_arms)))
    with pytest.raises(SystemExit) as e:
        mod.main(["--plan", "plan.npz", "--allow-robot-mismatch"])
    assert e.value.code == 99 and ran == [{"allow_robot_mismatch": True}]


def test_a_plan_for_the_run_robot_runs(hil, monkeypatch):
    mod, ran = hil
    monkeypatch.setattr(mod.SwingPlan, "load", staticmethod(lambda path: _plan_for(PAPER_ROBOT)))
    with pytest.raises(SystemExit) as e:
        mod.main(["--plan", "plan.npz"])
    assert e.value.code == 99 and ran == [{"allow_robot_mismatch": False}]


def test_an_unreadable_plan_is_a_usage_error(hil, tmp_path, capsys):
    mod, ran = hil
    with pytest.raises(SystemExit) as e:
        mod.main(["--plan", str(tmp_path / "missing.npz")])
    assert e.value.code == 2 and not ran and "argument --plan" in capsys.readouterr().err


def test_robot_mismatch_names_nothing_for_equal_robots(hil):
    mod, _ = hil
    assert mod.robot_mismatch(PAPER_ROBOT, replace(PAPER_ROBOT, name="another name")) == ""

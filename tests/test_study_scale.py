"""The design study across scale: warm starts, the summary's optimum / interior logic, resume validation,
and the same numbers serially and on a Dask LocalCluster (through the script's --scheduler)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing
from brach_drake.scripts import design_study_args
from brach_drake.study import (
    MIN_BODY_LENGTH_M,
    PAPER_MASS_CASES,
    QUICK_ARM_LENGTHS_M,
    QUICK_BODY_FRACTIONS,
    SCALE_ARM_LENGTHS_M,
    SCALE_BODY_LENGTHS_M,
    SCALE_SPACING_RATIOS,
    SerialExecutor,
    column_tasks,
    optimum_location,
    plan_column,
    run_scale_study,
    scale_summary,
    validate_column,
)

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(arm_lengths_m=[0.3, 2.5], body_lengths_m=[0.0, 0.3], spacing_ratios=[1.29],
            cases=PAPER_MASS_CASES[:1], random_starts=1, plan_options={"num_steps": 30})
TINY_FLAGS = ["--arm-lengths", "0.3,2.5", "--body-lengths", "0,0.3", "--spacing-ratios", "1.29",
              "--cases", "case1", "--random-starts", "1", "--num-steps", "30"]


@pytest.fixture(autouse=True)
def _quiet_overflow():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def test_grids_cover_the_issue_ranges():
    assert min(SCALE_ARM_LENGTHS_M) == 0.3 and max(SCALE_ARM_LENGTHS_M) == 2.5
    assert (QUICK_ARM_LENGTHS_M[0], QUICK_ARM_LENGTHS_M[-1]) == (0.3, 2.5)  # --quick keeps both ends
    assert min(SCALE_BODY_LENGTHS_M) == 0.0 and max(SCALE_BODY_LENGTHS_M) == 0.6
    assert 1.29 in SCALE_SPACING_RATIOS and 1.6 in SCALE_SPACING_RATIOS
    tasks = column_tasks()
    assert len(tasks) == 3 * 11 * 2 and all(t["body_lengths_m"] == list(SCALE_BODY_LENGTHS_M) for t in tasks)
    with pytest.raises(ValueError, match="arm_lengths_m"):
        column_tasks(arm_lengths_m=[0.0])
    with pytest.raises(ValueError, match="random_starts"):
        column_tasks(random_starts=-1)


def test_warm_start_from_the_optimum_converges_at_once():
    """plan_swing(u_init=u*) starts at the optimum: same cost, at most two iterations (zero start: more)."""
    cold = plan_swing(PAPER_ROBOT, 0.4, num_steps=60)
    warm = plan_swing(PAPER_ROBOT, 0.4, num_steps=60, u_init=cold.u)
    assert cold.converged and warm.converged and cold.iterations > 2 >= warm.iterations
    assert warm.initial_cost == pytest.approx(cold.final_cost, rel=1e-9)
    assert warm.final_cost <= cold.final_cost * (1 + 1e-9)
    with pytest.raises(ValueError, match=r"u_init has shape \(5, 2\)"):
        plan_swing(PAPER_ROBOT, 0.4, num_steps=60, u_init=np.zeros((5, 2)))


def _record(costs, zero=None):
    """A column record with the given best costs (None: no converged start) and zero-start costs."""
    zero = costs if zero is None else zero
    designs = []
    for j, z in zip(costs, zero, strict=True):
        if j is None:
            designs.append({"status": "not_converged", "final_cost": None, "starts": {}})
        else:
            start = {"status": "converged", "final_cost": z} if z is not None else {"status": "not_converged"}
            best = "zero" if z == j else "random_0"
            designs.append({"status": "converged", "final_cost": j, "best_start": best,
                            "starts": {"zero": start}})
    return {"designs": designs}


def test_summary_optimum_interior_boundary_and_local_minima():
    """Hand-made columns with known answers: interior only strictly inside and below the no-body cost."""
    tasks = column_tasks(arm_lengths_m=[0.5, 1.0, 1.5, 2.0, 2.5], body_lengths_m=[0.0, 0.2, 0.4],
                         spacing_ratios=[1.29], cases=PAPER_MASS_CASES[:1])
    records = [
        _record([1.0, 0.8, 0.9]),                       # interior
        _record([1.0, 1.1, 1.2]),                       # optimum at no body
        _record([1.0, 0.9, 0.7], zero=[1.0, 0.95, 0.7]),  # optimum at the longest body; zero start worse once
        _record([None, 0.5, 0.6]),                      # no-body cost unknown: not counted interior
        _record([None, None, None]),                    # nothing converged
    ]
    (case,) = scale_summary(tasks, records).values()
    assert case["arm_lengths_m"] == [0.5, 1.0, 1.5, 2.0, 2.5]
    assert case["body_lengths_m"] == [MIN_BODY_LENGTH_M, 0.2, 0.4]
    assert case["optimum_m"] == [0.2, MIN_BODY_LENGTH_M, 0.4, 0.2, None]
    assert case["interior"] == [True, False, False, False, False]
    # An optimum at the longest body is flagged as the grid's edge, distinct from interior / shortest body.
    assert case["optimum_location"] == ["interior", "shortest_body", "grid_edge", "interior", None]
    assert case["cost_ratio"][:3] == pytest.approx([0.8, 1.0, 0.7]) and case["cost_ratio"][3:] == [None, None]
    assert case["interior_from_arm_length_m"] is None  # the largest arm has no interior optimum
    assert case["local_minima"]["designs"] == 11 and case["local_minima"]["zero_start_worse"] == 1
    # The boundary: interior from the smallest arm length after which every larger one is interior.
    records2 = [_record([1.0, 1.1, 1.2]), _record([1.0, 0.8, 0.9]), _record([1.0, 1.1, 1.2]),
                _record([1.0, 0.8, 0.9]), _record([1.0, 0.9, 0.95])]
    (case2,) = scale_summary(tasks, records2).values()
    assert case2["interior"] == [False, True, False, True, True]
    assert case2["interior_from_arm_length_m"] == 2.0


def test_damaged_column_record_is_refused():
    (task,) = column_tasks(arm_lengths_m=[0.5], body_lengths_m=[0.0], spacing_ratios=[1.29],
                           cases=PAPER_MASS_CASES[:1])
    good = {**_record([1.0]), "key": json.dumps(task, sort_keys=True)}
    validate_column(good)
    for damage in (lambda r: r["designs"][0].update(final_cost=math.nan),
                   lambda r: r["designs"][0].update(final_cost="1.0"),
                   lambda r: r["designs"][0].update(status="fine"),
                   lambda r: r["designs"].append(r["designs"][0]),
                   lambda r: r.pop("designs")):
        bad = json.loads(json.dumps(good))
        damage(bad)
        with pytest.raises((ValueError, KeyError)):
            validate_column(bad)


def test_scale_sweep_same_numbers_serially_and_on_a_dask_local_cluster(tmp_path):
    """The tiny sweep in this process (serial) and by the script on a Dask LocalCluster (--scheduler)."""
    distributed = pytest.importorskip("distributed")
    tasks = column_tasks(**TINY)
    serial = run_scale_study(tasks, tmp_path / "serial.jsonl", executor=SerialExecutor(), progress=False)
    assert all("error" not in r for r in serial)
    designs = [d for r in serial for d in r["designs"]]
    assert len(designs) == 4 and all(d["status"] == "converged" for d in designs)
    assert all(set(d["starts"]) >= {"zero", "random_0"} for d in designs)
    assert all(d["final_cost"] <= d["starts"]["zero"].get("final_cost", math.inf) for d in designs)

    # Workers are threads of this process; the script connects to the scheduler over TCP.
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        proc = subprocess.run(
            [sys.executable, str(ROOT / "diagrams" / "design_study.py"), "--scale", "--quick", *TINY_FLAGS,
             "--scheduler", cluster.scheduler_address, "--json", "--no-progress",
             "--out", str(tmp_path / "d")],
            capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout)
    saved = json.loads((tmp_path / "d" / "design_study_scale.json").read_text())
    assert saved["records"] == serial
    assert summary["scale"] == json.loads(json.dumps(scale_summary(tasks, serial)))
    case = summary["scale"]["case1"]
    assert case["arm_lengths_m"] == [0.3, 2.5] and len(case["optimum_m"]) == len(case["interior"]) == 2
    assert summary["scale_settings"]["scheduler"] == cluster.scheduler_address
    for png in ("scale_map.png", "scale_fig4.png"):
        assert (tmp_path / "d" / png).stat().st_size > 10_000


@pytest.mark.parametrize("args, flag", [
    (["--arm-lengths", "0.3"], "--arm-lengths"),  # only with --scale
    (["--scale", "--cases", "case9"], "--cases"),
    (["--scale", "--spacing-ratios", "2.5"], "--spacing-ratios"),  # bars out of reach
    (["--scale", "--body-lengths", "0,nan"], "--body-lengths"),
    (["--scale", "--arm-length", "1.0"], "--scale"),
])
def test_scale_flags_are_checked(args, flag, capsys):
    with pytest.raises(SystemExit) as stop:
        design_study_args(args)  # the command line of diagrams/design_study.py
    assert stop.value.code == 2 and f"argument {flag}" in capsys.readouterr().err


def test_optimum_location_names_the_three_places():
    assert [optimum_location(i, 4) for i in range(4)] == [
        "shortest_body", "interior", "interior", "grid_edge"]
    assert optimum_location(0, 1) == "shortest_body"
    with pytest.raises(ValueError, match="index 3"):
        optimum_location(3, 3)


def test_fractions_scale_each_columns_body_lengths_with_its_arm():
    tasks = column_tasks(arm_lengths_m=[0.5, 2.0], spacing_ratios=[1.29], cases=PAPER_MASS_CASES[:1],
                         body_length_fractions=(0.0, 0.1, 0.3))
    assert [t["body_lengths_m"] for t in tasks] == [pytest.approx([0.0, 0.05, 0.15]),
                                                    pytest.approx([0.0, 0.2, 0.6])]
    records = [_record([1.0, 0.8, 0.9]), _record([1.0, 0.9, 0.7])]
    (case,) = scale_summary(tasks, records).values()
    assert case["body_lengths_m"] is None  # the columns' grids differ
    assert case["body_lengths_by_arm_m"] == [[MIN_BODY_LENGTH_M, 0.05, 0.15], [MIN_BODY_LENGTH_M, 0.2, 0.6]]
    assert case["optimum_m"] == [0.05, 0.6] and case["optimum_location"] == ["interior", "grid_edge"]
    with pytest.raises(ValueError, match="not both"):
        column_tasks(body_lengths_m=[0.0, 0.3], body_length_fractions=(0.0, 0.1))
    with pytest.raises(ValueError, match="body_length_fractions"):
        column_tasks(body_length_fractions=(-0.1, 0.2))


def test_quick_grid_brackets_case2_optimum_at_long_arms():
    """Issue 23 item 6: at 2.5 m arms (bars 1.29 L) the full grid's optimum of case 2 is 0.4 m
    (``docs/design_study.md``). The fixed quick grid 0, 0.3, 0.6 m misses it and lands on its edge (flagged
    so); the scaled quick grid (fractions of L) has its best design strictly inside, at 0.4 m (zero and warm
    starts, the study's 300 knots)."""
    case2 = [c for c in PAPER_MASS_CASES if c.name == "case2"]
    common = dict(arm_lengths_m=[2.5], spacing_ratios=[1.29], cases=case2, random_starts=0)
    out = {}
    for name, grid in (("fixed", dict(body_lengths_m=(0.0, 0.3, 0.6))),
                       ("scaled", dict(body_length_fractions=QUICK_BODY_FRACTIONS))):
        tasks = column_tasks(**common, **grid)
        out[name] = scale_summary(tasks, [plan_column(t) for t in tasks])["case2"]
    assert out["fixed"]["optimum_location"] == ["grid_edge"] and out["fixed"]["optimum_m"] == [0.6]
    assert out["fixed"]["interior"] == [False]
    assert out["scaled"]["optimum_location"] == ["interior"] and out["scaled"]["interior"] == [True]
    assert out["scaled"]["optimum_m"] == [pytest.approx(0.4)]

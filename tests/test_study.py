"""Design-study sweeps: body model, executors (serial, process pool, Dask), streaming and resume,
failure records, the arm-mass trend and the plots' data."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from brach_drake.params import PAPER_ROBOT  # noqa: E402
from brach_drake.study import (  # noqa: E402
    MIN_BODY_LENGTH_M,
    PAPER_MASS_CASES,
    Design,
    DesignResult,
    SerialExecutor,
    arm_mass_designs,
    body_length_designs,
    evaluate_design,
    plan_metrics,
    plot_arm_mass_study,
    plot_body_length_study,
    read_results,
    run_sweep,
    study_curves,
    study_summary,
)

ROOT = Path(__file__).resolve().parents[1]
COUNT_ENV = "BRACH_STUDY_TEST_COUNT_DIR"


# --- stand-in evaluations (top-level, so that process pools can pickle them) ----------------------------


def fake_evaluate(design: Design, spacing_m: float, height_m: float, options: dict) -> DesignResult:
    """A cheap deterministic stand-in for the planner; leaves one marker file per call in $COUNT_ENV."""
    count_dir = os.environ.get(COUNT_ENV)
    if count_dir:
        marker = Path(count_dir) / f"{design.name}@{time.monotonic_ns()}@{os.getpid()}"
        marker.touch()
    time.sleep(float(options.get("sleep_s", 0.0)))
    cost = (design.body_length_m - 0.2) ** 2 + design.arm_mass_fraction + spacing_m
    return DesignResult(design=design, spacing_m=spacing_m, height_m=height_m, options=options,
                        status="converged", final_cost=cost, initial_cost=10 * cost, iterations=3,
                        converged=True)


def evaluations(count_dir: Path) -> list[str]:
    """Names of the designs evaluated (one entry per call)."""
    return sorted(p.name.split("@")[0] for p in count_dir.iterdir())


def _numbers(r: DesignResult) -> tuple:
    return (r.design, r.status, r.final_cost, r.initial_cost, r.iterations, r.converged, r.duration_s,
            r.peak_torque_nm, r.energy_j, r.effort_n2m2s, r.final_hand_error_m)


@pytest.fixture(autouse=True)
def _quiet_overflow():
    # The generated dynamics code may warn about overflow in rejected line-search rollouts.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


# --- body model and designs -------------------------------------------------------------------------------


def test_design_body_model_reproduces_the_paper_table_axial_inertias():
    """Cross sections come from the paper's Z values: a design with the paper robot's masses and lengths
    gets exactly the table's axial inertias, and in-plane inertias of uniform cuboids m (l^2 + w^2) / 12."""
    d = Design("paper", "check", PAPER_ROBOT.body_length_m, PAPER_ROBOT.body_mass_kg, PAPER_ROBOT.arm_mass_kg)
    p = d.to_params()
    assert p.arm_inertia_axial_kgm2 == pytest.approx(PAPER_ROBOT.arm_inertia_axial_kgm2, rel=1e-12)
    assert p.body_inertia_axial_kgm2 == pytest.approx(PAPER_ROBOT.body_inertia_axial_kgm2, rel=1e-12)
    w_b = d.body_width_m
    assert w_b == pytest.approx(0.1869, abs=1e-4) and d.arm_width_m == pytest.approx(0.0607, abs=1e-4)
    assert p.body_inertia_inplane_kgm2 == pytest.approx(2.111 * (0.08182**2 + w_b**2) / 12, rel=1e-12)
    assert p.total_mass_kg == pytest.approx(PAPER_ROBOT.total_mass_kg)
    assert d.arm_mass_fraction == pytest.approx(0.133, abs=5e-4)  # the paper's 13.3 %


def test_design_grids():
    designs = body_length_designs([0.0, 0.3])
    assert [d.case for d in designs] == ["case1", "case1", "case2", "case2", "case3", "case3"]
    assert designs[0].body_length_m == MIN_BODY_LENGTH_M and designs[1].body_length_m == 0.3
    totals = sorted({round(d.total_mass_kg, 6) for d in designs})
    assert totals == [7.55, 9.05, 9.2025]  # "arm mass" of the paper's cases read as one arm
    assert all(d.arm_length_m == PAPER_ROBOT.arm_length_m for d in designs)
    arms = arm_mass_designs([0.05, 0.133, 0.3])
    assert [d.total_mass_kg for d in arms] == pytest.approx([PAPER_ROBOT.total_mass_kg] * 3)
    assert [d.arm_mass_fraction for d in arms] == pytest.approx([0.05, 0.133, 0.3])


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Design("x", "c", 0.0, 1.0, 1.0), "body_length_m"),
        (lambda: Design("x", "c", 0.1, float("nan"), 1.0), "body_mass_kg"),
        (lambda: Design("", "c", 0.1, 1.0, 1.0), "name"),
        (lambda: body_length_designs([-0.1]), ">= 0"),
        (lambda: body_length_designs([]), "empty"),
        (lambda: arm_mass_designs([0.5]), r"\(0, 0.5\)"),
        (lambda: run_sweep([]), "empty"),
        (lambda: run_sweep(body_length_designs([0.1]) * 2, evaluate=fake_evaluate), "duplicate"),
        (lambda: run_sweep(body_length_designs([0.1]), spacing_m=-1.0), "spacing_m"),
        (lambda: run_sweep(body_length_designs([0.1]), max_workers=0), "max_workers"),
        (lambda: study_curves([], "mass"), "quantity"),
    ],
)
def test_bad_input_raises_clear_value_error(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_plan_metrics_closed_form():
    """Constant torques and rates: energy |u . v| T, effort |u|^2 T, peak max |u|."""
    N, T = 10, 0.5
    t = np.linspace(0.0, T, N + 1)
    x = np.zeros((N + 1, 6))
    x[:, 4:6] = [3.0, -1.0]
    u = np.tile([1.0, 2.0], (N, 1))
    plan = SimpleNamespace(u=u, x=x, t=t, cost_history=np.array([5.0, 1.0]), iterations=2, converged=True,
                           solve_time_s=0.1, hand_path=np.tile([0.4, 0.03], (N + 1, 1)), spacing_m=0.4,
                           height_m=0.0)
    m = plan_metrics(plan)
    assert m["energy_j"] == pytest.approx(abs(1 * 3 - 2 * 1) * T)
    assert m["effort_n2m2s"] == pytest.approx(5.0 * T)
    assert m["peak_torque_nm"] == 2.0 and m["duration_s"] == pytest.approx(T)
    assert m["final_hand_error_m"] == pytest.approx(0.03)


def test_plan_metrics_costs_are_the_papers_cost_of_the_plan(paper_model):
    """final_cost is eq. 2 of the plan's own x, u; initial_cost eq. 2 of the zero-torque rollout (Euler steps
    of Drake's plant, not the planner's compiled kernels)."""
    from brach_drake.planning import plan_swing

    plan = plan_swing(PAPER_ROBOT, 0.4, num_steps=60)
    N, T = len(plan.u), plan.duration_s
    dt = T / N
    Q, R = np.diag([0, 0, 0, 0.02, 0.02, 0.02]), np.diag([0.3, 0.3])  # the paper's weights (Sec. IV)
    Qf = np.diag([6400.0] * 3 + [1e-5] * 3)
    goal = np.concatenate([plan.qT, np.zeros(3)])

    def J(x, u):  # eq. 2, the running cost scaled by dt
        e = x[-1] - goal
        return e @ Qf @ e + dt * sum(xi @ Q @ xi + ui @ R @ ui for xi, ui in zip(x[:-1], u, strict=True))

    rollout = [np.concatenate([plan.q0, np.zeros(3)])]
    for _ in range(N):
        rollout.append(rollout[-1] + dt * paper_model.dynamics(rollout[-1], np.zeros(2)))
    m = plan_metrics(plan)
    assert m["final_cost"] == pytest.approx(J(plan.x, plan.u), rel=1e-9)
    assert m["initial_cost"] == pytest.approx(J(np.array(rollout), np.zeros((N, 2))), rel=1e-6)
    assert m["final_cost"] < 1e-2 * m["initial_cost"]  # the solver did its work: not the zero-torque swing


# --- executors ---------------------------------------------------------------------------------------------

SMALL = [body_length_designs([0.0, 0.3], PAPER_MASS_CASES[:1])[i] for i in (0, 1)]


@pytest.fixture(scope="module")
def serial_small():
    return run_sweep(SMALL, executor=SerialExecutor(), progress=False)


def test_process_pool_gives_the_serial_numbers(serial_small):
    assert [r.status for r in serial_small] == ["converged", "converged"]
    assert serial_small[0].final_cost != serial_small[1].final_cost
    pooled = run_sweep(SMALL, max_workers=2, progress=False)  # the default: a local process pool
    assert [_numbers(r) for r in pooled] == [_numbers(r) for r in serial_small]


def test_dask_local_cluster_executor(serial_small):
    distributed = pytest.importorskip("distributed")
    cluster = dict(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None)
    with distributed.Client(**cluster) as client:
        results = run_sweep(SMALL, executor=client.get_executor(), progress=False)
    assert [_numbers(r) for r in results] == [_numbers(r) for r in serial_small]


# --- streaming, interruption and resume -------------------------------------------------------------------


def test_resume_after_a_cut_off_line(tmp_path, monkeypatch):
    """A file cut mid-line: the partial line is discarded, the finished designs are not evaluated again, no
    design is lost, and the numbers are those of an uninterrupted run."""
    count_dir = tmp_path / "calls"
    count_dir.mkdir()
    monkeypatch.setenv(COUNT_ENV, str(count_dir))
    designs = body_length_designs([0.0, 0.1, 0.2, 0.3, 0.4, 0.5], PAPER_MASS_CASES[:1])
    out = tmp_path / "sweep.jsonl"
    first = run_sweep(designs, output=out, evaluate=fake_evaluate, executor=SerialExecutor(), progress=False)
    assert len(evaluations(count_dir)) == 6
    lines = out.read_bytes().split(b"\n")
    assert len(lines) == 7 and lines[-1] == b""  # six complete lines
    out.write_bytes(b"\n".join(lines[:3]) + b"\n" + lines[3][: len(lines[3]) // 2])  # 3 lines + half a line
    for p in count_dir.iterdir():
        p.unlink()

    resumed = run_sweep(designs, output=out, evaluate=fake_evaluate, executor=SerialExecutor(),
                        progress=False)
    done_before = [json.loads(line)["design"]["name"] for line in lines[:3]]
    redone = evaluations(count_dir)
    assert len(redone) == 3 and not set(redone) & set(done_before)
    assert [_numbers(r) for r in resumed] == [_numbers(r) for r in first]
    records = read_results(out)
    assert sorted(r["design"]["name"] for r in records) == sorted(d.name for d in designs)
    assert out.read_bytes().endswith(b"\n") and len(out.read_bytes().split(b"\n")) == 7

    # A third run finds everything done and evaluates nothing.
    for p in count_dir.iterdir():
        p.unlink()
    again = run_sweep(designs, output=out, evaluate=fake_evaluate, executor=SerialExecutor(), progress=False)
    assert evaluations(count_dir) == [] and [_numbers(r) for r in again] == [_numbers(r) for r in first]


def test_killed_sweep_resumes_without_recomputing(tmp_path):
    """SIGKILL a sweep midway (a real interruption), then resume it in the process pool."""
    count_dir = tmp_path / "calls"
    count_dir.mkdir()
    out = tmp_path / "sweep.jsonl"
    designs = body_length_designs(np.linspace(0.0, 0.5, 8), PAPER_MASS_CASES[:1])
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT / "tests")!r})
        from test_study import fake_evaluate
        from brach_drake.study import SerialExecutor, body_length_designs, PAPER_MASS_CASES, run_sweep
        import numpy as np
        designs = body_length_designs(np.linspace(0.0, 0.5, 8), PAPER_MASS_CASES[:1])
        run_sweep(designs, output={str(out)!r}, evaluate=fake_evaluate, executor=SerialExecutor(),
                  plan_options={{"sleep_s": 0.25}}, progress=False)
    """)
    env = {**os.environ, COUNT_ENV: str(count_dir)}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, cwd=ROOT)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not out.exists() or out.read_bytes().count(b"\n") < 3):
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = [r["design"]["name"] for r in read_results(out)]
    assert 3 <= len(finished) < len(designs), "the sweep should have been killed midway"
    calls_before = evaluations(count_dir)
    for p in count_dir.iterdir():
        p.unlink()

    os.environ[COUNT_ENV] = str(count_dir)  # inherited by the pool's workers
    try:
        with ProcessPoolExecutor(2) as pool:
            results = run_sweep(designs, output=out, evaluate=fake_evaluate, executor=pool,
                                plan_options={"sleep_s": 0.25}, progress=False)
    finally:
        del os.environ[COUNT_ENV]
    redone = evaluations(count_dir)
    assert sorted(redone) == sorted(set(d.name for d in designs) - set(finished))
    assert len(calls_before) + len(redone) <= len(designs) + 1  # at most the one in flight is repeated
    assert [r.design for r in results] == designs and all(r.valid for r in results)
    assert sorted(r["design"]["name"] for r in read_results(out)) == sorted(d.name for d in designs)


def test_damaged_file_never_crashes(tmp_path):
    out = tmp_path / "sweep.jsonl"
    out.write_bytes(b'{"not": "a record"}\n\x00\xffgarbage\n{"key": "unrelated", "x": 1}\n{"trunc')
    records = read_results(out)
    assert [r["key"] for r in records] == ["unrelated"]
    assert out.read_bytes() == b'{"key": "unrelated", "x": 1}\n'  # repaired
    results = run_sweep(SMALL, output=out, evaluate=fake_evaluate, executor=SerialExecutor(), progress=False)
    assert len(results) == 2 and len(read_results(out)) == 3


# --- failures are recorded, not dropped, not plotted ------------------------------------------------------


def test_unreachable_bar_is_recorded_as_infeasible(tmp_path):
    short = Design("short_arms", "case1", 0.2, 3.5, 2.025, arm_length_m=0.15)  # 2 L = 0.3 m < 0.4 m
    out = tmp_path / "s.jsonl"
    (r,) = run_sweep([short], output=out, executor=SerialExecutor(), progress=False)
    assert r.status == "infeasible" and not r.valid and "out of reach" in r.message
    assert r.final_cost is None
    (rec,) = read_results(out)
    assert rec["status"] == "infeasible" and "out of reach" in rec["message"]
    ax = plot_body_length_study([r])
    lines = {line.get_gid(): line for line in ax.lines}
    assert len(lines["curve:case1"].get_xdata()) == 0 and "optimum:case1" not in lines
    assert lines["failed"].get_xdata().tolist() == [0.2]  # marked on the axis
    plt.close("all")


def test_planner_exception_is_recorded_as_error():
    (d,) = SMALL[:1]
    r = evaluate_design(d, 0.4, 0.0, {"no_such_option": 1})
    assert r.status == "error" and "no_such_option" in r.message and not r.valid


def test_non_converged_design_is_marked_and_not_plotted():
    designs = body_length_designs([0.0, 0.1, 0.3], PAPER_MASS_CASES[:1])
    good = run_sweep([designs[0], designs[2]], executor=SerialExecutor(), progress=False)
    (bad,) = run_sweep([designs[1]], executor=SerialExecutor(), plan_options={"max_iterations": 1},
                       progress=False)
    assert [r.status for r in good] == ["converged", "converged"]
    assert bad.status == "not_converged" and not bad.converged and bad.final_cost is not None
    # Give the failed design the lowest cost of all: counted as a design point, it would be the optimum.
    bad = replace(bad, final_cost=0.5 * min(r.final_cost for r in good))
    results = [good[0], bad, good[1]]
    best_good = min(good, key=lambda r: r.final_cost).design.body_length_m

    curve = study_curves(results)["case1"]
    assert curve.converged.tolist() == [True, False, True]
    assert curve.valid_x.tolist() == [designs[0].body_length_m, designs[2].body_length_m]
    summary = study_summary(results, [])
    assert summary["body_length"]["case1"]["converged"] == [True, False, True]

    ax = plot_body_length_study(results)
    lines = {line.get_gid(): line for line in ax.lines}
    assert lines["curve:case1"].get_xdata().tolist() == curve.valid_x.tolist()
    assert bad.final_cost not in lines["curve:case1"].get_ydata().tolist()
    assert lines["not_converged"].get_xdata().tolist() == [designs[1].body_length_m]
    # the optimum is the best converged design, plotted there, and not the failure of lower cost
    assert curve.optimum == best_good != designs[1].body_length_m
    assert lines["optimum:case1"].get_xdata().tolist() == [best_good]
    plt.close("all")


# --- physics: the paper's arm-mass finding ----------------------------------------------------------------


def test_lighter_arms_cost_less_on_three_points():
    """Paper, Sec. VI-B: "the lighter the arm is, the lower the cost will be" (fixed total mass)."""
    designs = arm_mass_designs([0.05, 0.133, 0.3])
    results = run_sweep(designs, executor=SerialExecutor(), progress=False)
    assert all(r.valid for r in results)
    assert all(r.final_hand_error_m < PAPER_ROBOT.capture_radius_m for r in results)
    costs = [r.final_cost for r in results]
    assert costs[0] < costs[1] < costs[2], costs
    ax = plot_arm_mass_study(results)
    (curve,) = [line for line in ax.lines if line.get_gid() == "curve:arm_mass"]
    assert curve.get_xdata() == pytest.approx([5.0, 13.3, 30.0])
    plt.close("all")


def test_design_study_script_quick_json(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(ROOT / "diagrams" / "design_study.py"), "--quick", "--json", "--workers", "2",
         "--no-progress", "--out", str(tmp_path)],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout)
    for case in ("case1", "case2", "case3"):
        c = summary["body_length"][case]
        assert c["lengths_m"] == [MIN_BODY_LENGTH_M, 0.2, 0.4, 0.6]
        assert len(c["final_cost"]) == len(c["converged"]) == 4
        assert c["optimum_m"] in c["lengths_m"]
    a = summary["arm_mass"]
    assert a["arm_fraction"] == pytest.approx([0.05, 0.133, 0.3]) and len(a["final_cost"]) == 3
    for png in ("body_length.png", "arm_mass.png"):
        assert (tmp_path / png).stat().st_size > 10_000
    saved = json.loads((tmp_path / "design_study.json").read_text())
    assert len(saved["records"]) == 15 and saved["body_length"] == summary["body_length"]
    assert len(read_results(tmp_path / "design_study.jsonl")) == 15
    # Rerunning resumes: nothing to evaluate, same numbers.
    rerun = subprocess.run(proc.args, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert rerun.returncode == 0 and json.loads(rerun.stdout)["body_length"] == summary["body_length"]


def test_result_record_round_trip():
    r = fake_evaluate(SMALL[0], 0.4, 0.0, {})
    back = DesignResult.from_record(json.loads(json.dumps(r.to_record())))
    assert back == r and back.key == r.key
    assert replace(r, spacing_m=0.5).key != r.key

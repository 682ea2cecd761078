"""Benchmark of the iLQR swing planner (issue 3): wall time, time split, scaling with N and two peers.

The problem is the paper's swing (Sec. IV, eq. 2-4; ``brach_drake.planning``): PAPER_ROBOT, bars 0.4 m
apart, N = 300 explicit Euler steps, from zero torques, for T = 0.66 s (the paper's swing time) and
T = 2 T_freefall (the paper's rule). Measured, in one run:

* our iLQR (``solve_ilqr`` on ``EulerSwingDynamics`` + ``swing_cost``, built as ``plan_swing`` builds
  it), both derivative paths; the time split into linearization, backward and forward pass; the solve time for
  N = 150, 300, 600, 1200 and its fitted exponent;
* ``plan_swing`` end to end, warm (the design's compiled dynamics and T_freefall already cached, as in a
  ladder traversal or a study) and cold (the first call for a design not seen before: it compiles the
  dynamics and, for T = 2 T_freefall, simulates the free fall);
* Drake's ``DirectTranscription`` of the continuous plant with a fixed time step (Drake's constraint is
  then x_{i+1} = x_i + dt f(x_i, u_i): our Euler step, checked below), same cost, x0 fixed, solved by
  SNOPT and IPOPT from the zero-torque rollout and from our iLQR solution (the second measures the optimum);
* Crocoddyl's FDDP (optional ``bench`` extra) on a Pinocchio model of the same chain, after checking its
  dynamics, rollout and cost against ours. Its ``IntegratedActionModelEuler`` is semi-implicit
  (v+ = v + dt a, q+ = q + dt v+), so it solves a slightly different problem; we compare with it as it is,
  and also run our iLQR on that same semi-implicit problem (the library's
  ``EulerSwingDynamics(scheme="semi_implicit")``, ``plan_swing(discretization="semi_implicit_euler")``) for
  a like-for-like time and cost.

The machine has 2 cores shared with other work, so timings are noisy: every time is a median of repeated
runs, taken round-robin over the cases compared (one run of each per round, so that a burst of load hits
all alike); the load average is recorded. The transcription solves take seconds to minutes and run once.

Usage: ``python benchmarks/bench_ilqr.py [--quick] [--out benchmarks/results/ilqr.json]
[--ipopt-time-limit 30]``
"""

from __future__ import annotations

import argparse
import importlib.metadata
import itertools
import json
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from peers import (  # benchmarks/peers: the problem and the peer solvers (this script's directory)
    SPACING_M,
    SwingProblem,
    build_transcription,
    check_crocoddyl,
    crocoddyl_problem,
    crocoddyl_status,
    fit_exponent,
    new_design,
    paper_problem,
    rollout,
    solve_ours,
    solve_transcription,
)

from brach_drake.ilqr import IlqrResult
from brach_drake.params import PAPER_ROBOT, RobotParams
from brach_drake.planning import PAPER_SWING_TIME_S, EulerSwingDynamics, plan_swing
from brach_drake.provenance import with_provenance
from brach_drake.symbolic_dynamics import compiled_swing_dynamics

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = REPO_ROOT / "benchmarks" / "results" / "ilqr.json"
SCALING_STEPS = (150, 300, 600, 1200)


def _median(values: list[float]) -> float:
    return float(statistics.median(values))


# ----------------------------------------------------------------------------------------------------------
# Our iLQR
# ----------------------------------------------------------------------------------------------------------


def _ilqr_record(result: IlqrResult) -> dict:
    it = max(result.iterations, 1)
    return {
        "wall_s": result.wall_time_s, "iterations": result.iterations, "cost": float(result.cost_history[-1]),
        "initial_cost": float(result.cost_history[0]), "converged": result.converged, "reason": result.reason,
        "linearize_s": result.time_linearize_s, "backward_s": result.time_backward_s,
        "forward_s": result.time_forward_s,
        "per_iteration_ms": {
            "total": 1e3 * result.wall_time_s / it, "linearize": 1e3 * result.time_linearize_s / it,
            "backward": 1e3 * result.time_backward_s / it, "forward": 1e3 * result.time_forward_s / it,
        },
    }


def _summarize(runs: list[dict]) -> dict:
    """Median over runs of the times; the solver outcome of the median run (all runs are identical)."""
    walls = [r["wall_s"] for r in runs]
    mid = runs[int(np.argsort(walls)[len(walls) // 2])]
    out = dict(mid)
    out.update(median_s=_median(walls), min_s=min(walls), max_s=max(walls), runs=len(runs),
               wall_s_all=walls)
    for key in ("linearize_s", "backward_s", "forward_s"):
        out[key] = _median([r[key] for r in runs])
    it = max(out["iterations"], 1)
    out["per_iteration_ms"] = {"total": 1e3 * out["median_s"] / it}
    for key in ("linearize_s", "backward_s", "forward_s"):
        out["per_iteration_ms"][key[:-2]] = 1e3 * out[key] / it
    out.pop("wall_s", None)
    return out


def bench_ilqr(cases: list[tuple[SwingProblem, str]], repeats: int) -> list[tuple[dict, IlqrResult]]:
    """Time solve_ilqr on each (problem, derivatives) case, round-robin (one run of each case per round),
    so that a burst of load from other work hits all cases alike. Returns (row, last result) per case."""
    built = []
    for problem, derivatives in cases:
        t0 = time.perf_counter()
        dynamics = EulerSwingDynamics(problem.params, problem.dt_s, derivatives)
        built.append((dynamics, time.perf_counter() - t0))
    runs: list[list[dict]] = [[] for _ in cases]
    results: list[IlqrResult | None] = [None] * len(cases)
    for _ in range(repeats):
        for j, (problem, _) in enumerate(cases):
            results[j] = solve_ours(problem, built[j][0])
            runs[j].append(_ilqr_record(results[j]))
    out = []
    for (problem, derivatives), (_, build_s), case_runs, result in zip(cases, built, runs, results,
                                                                       strict=True):
        row = _summarize(case_runs)
        row.update(problem=problem.name, duration_s=problem.duration_s, num_steps=problem.num_steps,
                   derivatives=derivatives, build_s=build_s)
        out.append((row, result))
    return out


_DESIGN_IDS = itertools.count(1)


def bench_plan_swing(duration_s: float | None, repeats: int) -> list[dict]:
    """plan_swing end to end for PAPER_ROBOT, warm and cold, round-robin (one run of each per round).

    Warm: after an untimed call, so the design's compiled dynamics (and T_freefall for ``duration_s=None``)
    are cached. Cold: the first call for a new design (``new_design``), which builds its symbolic model and
    simulates the free fall; the on-disk cache of symbolic models is pointed at an empty directory for these
    calls, so that no earlier run has seen the design (the compiled machine code, shared by all designs of the
    same structure, stays loaded).
    """
    plan_swing(PAPER_ROBOT, SPACING_M, duration_s=duration_s)  # fills the caches for the warm runs
    runs: dict[str, list] = {"warm": [], "cold": []}
    plans = {}
    saved = os.environ.get("BRACH_DRAKE_CACHE_DIR")
    with tempfile.TemporaryDirectory() as empty:
        for _ in range(repeats):
            for mode, params in (("warm", PAPER_ROBOT), ("cold", new_design(next(_DESIGN_IDS)))):
                if mode == "cold":
                    os.environ["BRACH_DRAKE_CACHE_DIR"] = empty
                try:
                    t0 = time.perf_counter()
                    plans[mode] = plan_swing(params, SPACING_M, duration_s=duration_s)
                    runs[mode].append((time.perf_counter() - t0, plans[mode].solve_time_s))
                finally:
                    if saved is None:
                        os.environ.pop("BRACH_DRAKE_CACHE_DIR", None)
                    else:
                        os.environ["BRACH_DRAKE_CACHE_DIR"] = saved
    designs = {"warm": "PAPER_ROBOT, caches filled by an untimed call",
               "cold": "PAPER_ROBOT with body mass + k ppb, a new k per run (misses every cache but the "
                       "compiled machine code)"}
    rows = []
    for mode, mode_runs in runs.items():
        walls = [w for w, _ in mode_runs]
        plan = plans[mode]
        rows.append({"mode": mode, "design": designs[mode], "median_s": _median(walls), "min_s": min(walls),
                     "max_s": max(walls), "runs": repeats, "wall_s_all": walls,
                     "solve_median_s": _median([s for _, s in mode_runs]),
                     "outside_solve_median_s": _median([w - s for w, s in mode_runs]),
                     "iterations": plan.iterations, "cost": plan.final_cost, "converged": plan.converged,
                     "duration_s": plan.duration_s})
    return rows


# ----------------------------------------------------------------------------------------------------------
# Head to head: our iLQR against the peers (benchmarks/peers)
# ----------------------------------------------------------------------------------------------------------


HEAD_TO_HEAD_LABELS = {
    "plan_swing explicit": "plan_swing, explicit Euler (ours, the paper's problem)",
    "plan_swing semi-implicit": "plan_swing, semi-implicit Euler (Crocoddyl's problem)",
    "fddp": "Crocoddyl FDDP, semi-implicit Euler, 1 thread",
}
_DISCRETIZATION = {"plan_swing explicit": "explicit_euler", "plan_swing semi-implicit": "semi_implicit_euler"}


def head_to_head(problems: list[SwingProblem], repeats: int, croc_ok: bool) -> list[dict]:
    """``plan_swing`` end to end (both schemes, warm caches) and Crocoddyl's FDDP (1 thread), all from zero
    torque, on every problem, round-robin over all cases of all problems (one run of each per round), so that
    a burst of load hits all alike. FDDP's time is its ``solve`` (the problem built beforehand). Wall time
    and the calling thread's CPU time (``time.thread_time``; FDDP runs in it with 1 thread) are both
    recorded: on a loaded machine the longer runs are preempted more often, which CPU time does not see."""
    import_croc = croc_ok
    solvers = {}
    if import_croc:
        import crocoddyl

        for p in problems:
            shooting, _ = crocoddyl_problem(p, nthreads=1)
            solvers[p.name] = (crocoddyl.SolverFDDP(shooting), shooting)
    cases = [(p, name) for p in problems for name in HEAD_TO_HEAD_LABELS if name != "fddp" or import_croc]
    for p, name in cases:  # untimed: fill plan_swing's caches (compiled dynamics, T_freefall) per design
        if name in _DISCRETIZATION:
            plan_swing(p.params, p.spacing_m, duration_s=p.duration_s, num_steps=p.num_steps,
                       discretization=_DISCRETIZATION[name])
    runs: dict[tuple[str, str], list[dict]] = {(p.name, name): [] for p, name in cases}
    for _ in range(repeats):
        for p, name in cases:
            if name in _DISCRETIZATION:
                t0, c0 = time.perf_counter(), time.thread_time()
                plan = plan_swing(p.params, p.spacing_m, duration_s=p.duration_s, num_steps=p.num_steps,
                                  discretization=_DISCRETIZATION[name])
                wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
                runs[(p.name, name)].append({"wall_s": wall, "cpu_s": cpu, "solve_s": plan.solve_time_s,
                                             "iterations": plan.iterations, "cost": plan.final_cost,
                                             "converged": plan.converged, "reason": plan.reason})
            else:
                solver, shooting = solvers[p.name]
                us0 = [np.zeros(2)] * p.num_steps
                xs0 = shooting.rollout(us0)  # the zero-torque rollout, as our iLQR starts
                t0, c0 = time.perf_counter(), time.thread_time()
                converged = solver.solve(xs0, us0, p.ilqr_options.max_iterations, False)
                wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
                runs[(p.name, name)].append({"wall_s": wall, "cpu_s": cpu, "solve_s": wall,
                                             "iterations": int(solver.iter),
                                             "cost": float(solver.cost), "converged": bool(converged),
                                             "stop": float(solver.stop)})
    rows = []
    for p, name in cases:
        r = runs[(p.name, name)]
        walls = [x["wall_s"] for x in r]
        row = dict(r[0], median_s=_median(walls), min_s=min(walls), max_s=max(walls), runs=len(r),
                   wall_s_all=walls, solve_median_s=_median([x["solve_s"] for x in r]),
                   cpu_median_s=_median([x["cpu_s"] for x in r]))
        for key in ("wall_s", "solve_s", "cpu_s"):
            row.pop(key)
        row["per_iteration_ms"] = 1e3 * row["median_s"] / max(row["iterations"], 1)
        row["cpu_per_iteration_ms"] = 1e3 * row["cpu_median_s"] / max(row["iterations"], 1)
        row.update(case=name, label=HEAD_TO_HEAD_LABELS[name], problem=p.name, num_steps=p.num_steps,
                   duration_s=p.duration_s,
                   discretization="explicit" if name == "plan_swing explicit" else "semi-implicit")
        rows.append(row)
    return rows


# ----------------------------------------------------------------------------------------------------------
# MPC: warm-started re-plans along a disturbed swing
# ----------------------------------------------------------------------------------------------------------


MPC_PUSH = np.array([0.0, 0.0, 0.0, 0.4, -0.4, 0.4])  # rad/s, added to the state at the push
MPC_PUSH_TIME_S = 0.15
MPC_UPDATE_KNOTS = 5  # a re-plan every 5 knots = 11 ms (91 Hz) at N = 300, T = 0.66 s


def mpc_swing(plan, true_params: RobotParams, update_knots: int, push: np.ndarray, push_time_s: float,
              replan: bool, max_iterations: int | None = None) -> dict:
    """The swing of ``plan`` on a robot with ``true_params`` (the same Euler step), pushed (``push`` added to
    the state) at ``push_time_s``. Between updates u = u_i + K_i (x - x_i) of the current plan; every
    ``update_knots`` knots, with ``replan``, a SwingReplanner re-plan from the state there, warm-started from
    the previous re-plan. Returns the per-update times and iterations and the final hand error."""
    from brach_drake.kinematics import hand_position
    from brach_drake.replan import SwingReplanner

    N = plan.u.shape[0]
    dt = plan.duration_s / N
    true = EulerSwingDynamics(true_params, dt)
    replanner = SwingReplanner(plan) if max_iterations is None else SwingReplanner(plan,
                                                                                   max_iterations=max_iterations)
    current = replanner.replan(plan.x[0], 0.0, warm=plan) if replan else None
    ref_t, ref_x, ref_u, ref_K = plan.t, plan.x, plan.u, plan.K
    offset = 0
    x = plan.x[0].copy()
    times, cpu, iterations, horizons, converged = [], [], [], [], []
    push_knot = round(push_time_s / dt)
    for i in range(N):
        if i == push_knot:
            x = x + push
        if replan and i > 0 and i % update_knots == 0:
            c0 = time.thread_time()
            current = replanner.replan(x, i * dt, warm=current)
            cpu.append(time.thread_time() - c0)
            times.append(current.solve_time_s)
            iterations.append(current.iterations)
            horizons.append(current.u.shape[0])
            converged.append(current.converged)
        if current is not None:
            ref_t, ref_x, ref_u, ref_K = current.t, current.x, current.u, current.K
            offset = round(ref_t[0] / dt)
        j = i - offset
        u = ref_u[j] + ref_K[j] @ (x - ref_x[j])
        x = true.step(x[None], u[None])[0]
    hand = hand_position(true_params, x[:3])
    return {"update_times_s": times, "update_cpu_times_s": cpu, "iterations": iterations,
            "horizon_knots": horizons,
            "converged": converged, "final_hand_error_m": float(np.linalg.norm(hand - plan.target_bar)),
            "final_state": x}


def bench_mpc(repeats: int) -> dict:
    """The MPC row: PAPER_ROBOT's plan (T = 0.66 s, N = 300), a robot with a 10 % heavier body, a push at
    0.15 s; re-plans every 5 knots with the default iteration budget, against the plan's feedback alone.
    The swing is run ``repeats`` times; the update times of all runs are pooled (wall and thread CPU time)."""
    from brach_drake.replan import DEFAULT_MAX_ITERATIONS

    plan = plan_swing(PAPER_ROBOT, SPACING_M, duration_s=PAPER_SWING_TIME_S)
    true_params = replace(PAPER_ROBOT, body_mass_kg=1.1 * PAPER_ROBOT.body_mass_kg)
    mpc_swing(plan, true_params, MPC_UPDATE_KNOTS, MPC_PUSH, MPC_PUSH_TIME_S, True)  # untimed warm-up
    runs = [mpc_swing(plan, true_params, MPC_UPDATE_KNOTS, MPC_PUSH, MPC_PUSH_TIME_S, True)
            for _ in range(repeats)]
    without = mpc_swing(plan, true_params, MPC_UPDATE_KNOTS, MPC_PUSH, MPC_PUSH_TIME_S, False)
    t = 1e3 * np.concatenate([r["update_times_s"] for r in runs])
    c = 1e3 * np.concatenate([r["update_cpu_times_s"] for r in runs])
    first = runs[0]
    return {
        "setting": "PAPER_ROBOT plan T = 0.66 s, N = 300 (explicit Euler); true robot: body mass x 1.1; push "
                   f"{MPC_PUSH[3:].tolist()} rad/s at {MPC_PUSH_TIME_S} s; a re-plan every "
                   f"{MPC_UPDATE_KNOTS} knots from the true state, warm-started from the previous re-plan, "
                   f"default budget ({DEFAULT_MAX_ITERATIONS} iterations)",
        "runs": repeats, "updates_per_run": len(first["update_times_s"]), "updates": int(t.size),
        "median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)), "max_ms": float(t.max()),
        "cpu_median_ms": float(np.median(c)), "cpu_p95_ms": float(np.percentile(c, 95)),
        "cpu_max_ms": float(c.max()),
        "median_iterations": float(np.median(first["iterations"])),
        "max_iterations": int(max(first["iterations"])),
        "converged_fraction": float(np.mean(first["converged"])),
        "max_horizon_knots": int(max(first["horizon_knots"])),
        "final_hand_error_m": first["final_hand_error_m"],
        "final_hand_error_without_replanning_m": without["final_hand_error_m"],
        "update_times_ms": t.tolist(), "update_cpu_times_ms": c.tolist(), "iterations": first["iterations"],
        "horizon_knots": first["horizon_knots"],
    }


# ----------------------------------------------------------------------------------------------------------
# Set-up: compile once, then every process loads the cache
# ----------------------------------------------------------------------------------------------------------

_SETUP_SCRIPT = """
import json, time
t0 = time.perf_counter()
import numba  # noqa: F401
t1 = time.perf_counter()
import scipy.linalg  # noqa: F401  (numba imports it at its first compile or cache load)
t1b = time.perf_counter()
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing
t2, c2 = time.perf_counter(), time.process_time()
first = plan_swing(PAPER_ROBOT, 0.4, duration_s=0.66)
t3, c3 = time.perf_counter(), time.process_time()
second = plan_swing(PAPER_ROBOT, 0.4, duration_s=0.66)
t4, c4 = time.perf_counter(), time.process_time()
print(json.dumps({"import_numba_s": t1 - t0, "import_scipy_linalg_s": t1b - t1, "import_library_s": t2 - t1b,
                  "first_plan_s": t3 - t2,
                  "second_plan_s": t4 - t3, "setup_s": (t3 - t2) - (t4 - t3),
                  "setup_cpu_s": (c3 - c2) - (c4 - c3)}))
"""


def bench_setup(processes: int = 3) -> dict:
    """First-call compile time and the set-up of later processes, in fresh subprocesses sharing one empty
    cache (BRACH_DRAKE_CACHE_DIR and NUMBA_CACHE_DIR in a temporary directory): process 1 compiles every
    kernel, processes 2.. load them. Set-up = first plan_swing call - second call (the same solve); the
    imports (numba, and scipy.linalg, which numba imports at its first use when scipy is installed) are timed
    separately."""
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, BRACH_DRAKE_CACHE_DIR=os.path.join(tmp, "generated"),
                   NUMBA_CACHE_DIR=os.path.join(tmp, "numba"), PYTHONPATH=str(REPO_ROOT))
        for _ in range(processes):
            out = subprocess.run([sys.executable, "-c", _SETUP_SCRIPT], env=env, capture_output=True,
                                 text=True, check=True)
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    later = runs[1:]
    return {"processes": runs, "first_process_setup_s": runs[0]["setup_s"],
            "first_process_setup_cpu_s": runs[0]["setup_cpu_s"],
            "later_process_setup_cpu_median_s": _median([r["setup_cpu_s"] for r in later]),
            "later_process_setup_median_s": _median([r["setup_s"] for r in later]),
            "later_process_import_numba_median_s": _median([r["import_numba_s"] for r in later]),
            "later_process_import_scipy_linalg_median_s": _median(
                [r["import_scipy_linalg_s"] for r in later])}


# ----------------------------------------------------------------------------------------------------------
# Why numba: the same generated code as C (gcc, ctypes) against numba
# ----------------------------------------------------------------------------------------------------------


def _c_source(python_text: str) -> str:
    """The generated ``derivatives`` function (numba Python) as C, with a loop over knots."""
    body = python_text.split("def derivatives(", 1)[1].split("\n\n", 1)[0].splitlines()[1:]
    lines = []
    for line in body:
        target, expr = (s.strip() for s in line.split("=", 1))
        if "**" in expr:
            raise NotImplementedError("a non-square power in the generated code")
        expr = re.sub(r"\babs\(", "fabs(", expr)
        lines.append(f"    {'double ' if target.startswith('t') else ''}{target} = {expr};")
    return ("#include <math.h>\n"
            "static void derivatives(const double* c, double q0, double q1, double q2, double v0, double v1,"
            " double v2, double* d) {\n" + "\n".join(lines) + "\n}\n"
            "void derivatives_batch(const double* c, const double* x, long n, double* d) {\n"
            "    for (long i = 0; i < n; ++i) {\n"
            "        const double* s = x + 6 * i;\n"
            "        derivatives(c, s[0], s[1], s[2], s[3], s[4], s[5], d + 45 * i);\n"
            "    }\n}\n")


def bench_codegen(repeats: int) -> dict:
    """Compile time and run time of the generated symbolic derivatives (45 values per knot, 300 knots):
    numba (as the library compiles it) against C from the same expressions (gcc -O2 and -O3 -march=native,
    called through ctypes)."""
    import ctypes
    import shutil

    from numba import njit

    from brach_drake.symbolic_dynamics import generate_source

    text, c = generate_source(PAPER_ROBOT)
    rng = np.random.default_rng(0)
    x = np.ascontiguousarray(np.column_stack([rng.uniform(-3, 3, (300, 3)), rng.normal(0, 3, (300, 3))]))
    out: dict = {"knots": 300}
    # numba: the derivatives source compiled afresh (no cache) plus the same loop.
    scope: dict = {}
    src = text.split("\n\n\n", 1)[0] + "\n\n\n" + "@njit(cache=False)\ndef derivatives(" + \
        text.split("def derivatives(", 1)[1].split("\n\n", 1)[0] + "\n"
    exec(compile(src, "<codegen>", "exec"), scope)  # noqa: S102
    deriv = scope["derivatives"]

    @njit(cache=False)
    def batch(c, x, d):
        for i in range(x.shape[0]):
            deriv(c, x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5], d[i])

    d_numba = np.empty((300, 45))
    t0 = time.perf_counter()
    batch(c, x, d_numba)
    out["numba_compile_s"] = time.perf_counter() - t0
    impls = {"numba": lambda: batch(c, x, d_numba)}
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        out["c"] = "no C compiler"
    else:
        tmp = tempfile.mkdtemp()
        (Path(tmp) / "d.c").write_text(_c_source(text))
        for flags in (("-O2",), ("-O3", "-march=native")):
            key = "c " + " ".join(flags)
            lib = Path(tmp) / f"d{len(flags)}.so"
            t0 = time.perf_counter()
            subprocess.run([compiler, *flags, "-shared", "-fPIC", "-o", str(lib), str(Path(tmp) / "d.c"),
                            "-lm"], check=True)
            out[f"{key} compile_s"] = time.perf_counter() - t0
            f = ctypes.CDLL(str(lib)).derivatives_batch
            f.restype = None
            f.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long, ctypes.c_void_p]
            d_c = np.empty((300, 45))
            pc, px, pd = c.ctypes.data, x.ctypes.data, d_c.ctypes.data
            f(pc, px, 300, pd)
            out[f"{key} max_difference_to_numba"] = float(np.abs(d_c - d_numba).max())
            # keep=d_c: the output array stays alive as long as the call that writes into it
            impls[key] = lambda f=f, pc=pc, px=px, pd=pd, keep=d_c: f(pc, px, 300, pd)
        shutil.rmtree(tmp, ignore_errors=True)
    times: dict[str, list[float]] = {k: [] for k in impls}
    for _ in range(repeats):
        for k, call in impls.items():  # round-robin
            t0 = time.perf_counter()
            for _ in range(20):
                call()
            times[k].append((time.perf_counter() - t0) / 20)
    out["per_call_us"] = {k: 1e6 * _median(v) for k, v in times.items()}
    return out


# ----------------------------------------------------------------------------------------------------------
# The run
# ----------------------------------------------------------------------------------------------------------


def _progress(text: str) -> None:
    print(text, flush=True)


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def run(quick: bool, out: Path, time_limit_s: float, transcription: bool) -> dict:
    repeats = 3 if quick else 7
    repeats_slow = 1 if quick else 3
    t_start = time.perf_counter()
    croc_ok, croc_msg = crocoddyl_status()
    results: dict = {
        "benchmark": "benchmarks/bench_ilqr.py", "quick": quick,
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "python": sys.version.split()[0], "load_average_start": list(os.getloadavg()),
                    "numpy": np.__version__, "drake": importlib.metadata.version("drake"),
                    "numba": importlib.metadata.version("numba")},
        "repeats": {"fast": repeats, "slow": repeats_slow, "transcription": 1},
        "crocoddyl": {"available": croc_ok, "message": croc_msg},
        "ilqr": [], "plan_swing": [], "scaling": {}, "transcription": [], "head_to_head": [], "checks": {},
    }
    _progress(f"[setup] crocoddyl: {croc_msg}; repeats {repeats} (autodiff {repeats_slow}); "
              f"load average {os.getloadavg()[0]:.1f}")

    results["setup"] = bench_setup()
    s = results["setup"]
    _progress(f"[setup] fresh processes, empty cache: first {s['first_process_setup_s']:.1f} s of compile; "
              f"later processes {s['later_process_setup_median_s']:.2f} s set-up "
              f"({s['later_process_setup_cpu_median_s']:.2f} s CPU) "
              f"(+ imports: numba {s['later_process_import_numba_median_s']:.2f} s, scipy.linalg "
              f"{s['later_process_import_scipy_linalg_median_s']:.2f} s)")
    results["codegen"] = bench_codegen(repeats)
    _progress(f"[codegen] {results['codegen']}")

    problems = [paper_problem(PAPER_SWING_TIME_S, name="T=0.66s"), paper_problem(None, name="T=2Tff")]
    ours: dict[str, IlqrResult] = {}
    for derivatives, n_runs in (("symbolic", repeats), ("autodiff", repeats_slow)):
        for row, result in bench_ilqr([(problem, derivatives) for problem in problems], n_runs):
            results["ilqr"].append(row)
            if derivatives == "symbolic":
                ours[row["problem"]] = result
            per_it = row["per_iteration_ms"]
            _progress(f"[ilqr] {row['problem']} (T = {row['duration_s']:.3f} s) N={row['num_steps']} "
                      f"{derivatives}: median {row['median_s'] * 1e3:.2f} ms over {row['runs']}, "
                      f"{row['iterations']} it, J = {row['cost']:.6f}, per it lin/bwd/fwd "
                      f"{per_it['linearize']:.3f}/{per_it['backward']:.3f}/{per_it['forward']:.3f} ms")
    results["ilqr"].sort(key=lambda r: (r["problem"] != "T=0.66s", r["derivatives"] != "symbolic"))
    for problem in problems:
        duration = PAPER_SWING_TIME_S if problem.name == "T=0.66s" else None
        mine = ours[problem.name]
        for row in bench_plan_swing(duration, repeats):
            row["problem"] = problem.name
            results["plan_swing"].append(row)
            if row["mode"] == "warm":  # PAPER_ROBOT itself: exactly the problem timed above
                same = row["iterations"] == mine.iterations and _rel(
                    row["cost"], float(mine.cost_history[-1])) < 1e-12
                results["checks"][f"plan_swing_matches_problem[{problem.name}]"] = bool(same)
            else:  # a design 1e-9 away: the same iterations, the cost to ~1e-8
                same = row["iterations"] == mine.iterations and _rel(
                    row["cost"], float(mine.cost_history[-1])) < 1e-6
                results["checks"][f"plan_swing_cold_design_is_the_problem[{problem.name}]"] = bool(same)
            _progress(f"[plan_swing] {problem.name} {row['mode']}: median {row['median_s'] * 1e3:.1f} ms end "
                      f"to end (solve {row['solve_median_s'] * 1e3:.1f} ms, outside it "
                      f"{row['outside_solve_median_s'] * 1e3:.1f} ms), {row['iterations']} it, "
                      f"same problem: {same}")

    # Crocoddyl's model check, then the head to head on every N (T = 0.66 s) and at T = 2 T_ff.
    croc_valid = False
    if croc_ok:
        for problem in problems:
            check = check_crocoddyl(problem, np.array(ours[problem.name].u),
                                    compiled_swing_dynamics(problem.params))
            results["checks"][f"crocoddyl[{problem.name}]"] = check
            croc_valid = check["ok"] if problem is problems[0] else (croc_valid and check["ok"])
            verdict = "ok" if check["ok"] else "FAILED (not timed)"
            _progress(f"[crocoddyl] {problem.name}: model check {verdict} "
                      f"(accelerations {check['max_acceleration_error']:.1e}, rollout vs semi-implicit "
                      f"{check['max_rollout_error_vs_semi_implicit']:.1e}, cost rel. "
                      f"{check['cost_relative_error']:.1e})")
    h2h_problems = [paper_problem(PAPER_SWING_TIME_S, num_steps=N, name=f"T=0.66s,N={N}")
                    for N in SCALING_STEPS]
    h2h_problems.append(paper_problem(None, name="T=2Tff,N=300"))
    rows = head_to_head(h2h_problems, repeats, croc_valid)
    for row in rows:
        _progress(f"[head-to-head] {row['problem']} {row['case']}: median {row['median_s'] * 1e3:.2f} ms, "
                  f"{row['iterations']} it, {row['per_iteration_ms']:.3f} ms/it, J = {row['cost']:.9f}")
    results["head_to_head"] = rows
    scaling = {}
    for case in HEAD_TO_HEAD_LABELS:
        sel = [r for r in rows if r["case"] == case and r["problem"].startswith("T=0.66s")]
        if sel:
            Ns = [r["num_steps"] for r in sel]
            scaling[case] = {"num_steps": Ns, "median_s": [r["median_s"] for r in sel],
                             "iterations": [r["iterations"] for r in sel],
                             "per_iteration_ms": [r["per_iteration_ms"] for r in sel],
                             "cost": [r["cost"] for r in sel],
                             "exponent_solve_time": fit_exponent(Ns, [r["median_s"] for r in sel]),
                             "exponent_time_per_iteration": fit_exponent(
                                 Ns, [r["per_iteration_ms"] for r in sel])}
    results["scaling"] = scaling

    results["mpc"] = bench_mpc(repeats)
    m = results["mpc"]
    _progress(f"[mpc] {m['updates']} re-plans (horizon <= {m['max_horizon_knots']} knots): median "
              f"{m['median_ms']:.2f} ms, p95 {m['p95_ms']:.2f} ms, max {m['max_ms']:.2f} ms (CPU time: "
              f"median "
              f"{m['cpu_median_ms']:.2f}, p95 {m['cpu_p95_ms']:.2f} ms), iterations "
              f"median {m['median_iterations']:g} max {m['max_iterations']}; hand error at T "
              f"{1e3 * m['final_hand_error_m']:.1f} mm (without re-planning "
              f"{1e3 * m['final_hand_error_without_replanning_m']:.1f} mm)")

    if transcription:
        for problem in problems:
            mine = ours[problem.name]
            tr = build_transcription(problem)
            z = tr.guess(mine.x, mine.u)
            check = {"max_defect_at_our_solution": float(np.abs(tr.defects(z)).max()),
                     "cost_at_our_solution": tr.total_cost(z), "our_cost": float(mine.cost_history[-1])}
            results["checks"][f"transcription[{problem.name}]"] = check
            N = problem.num_steps
            u_zero = np.zeros((N, 2))
            x_zero = rollout(EulerSwingDynamics(problem.params, problem.dt_s), problem.x0, u_zero)
            solvers = ("snopt", "ipopt") if problem.name == "T=0.66s" else ("snopt",)
            for solver in solvers:
                for init, xi, ui in (("zero torque", x_zero, u_zero), ("our iLQR solution", mine.x, mine.u)):
                    row = solve_transcription(tr, problem, solver, xi, ui, time_limit_s)
                    row.pop("u", None)
                    row.update(problem=problem.name, init=init, build_s=tr.build_s)
                    results["transcription"].append(row)
                    if row["available"]:
                        _progress(f"[transcription] {problem.name} {solver} from {init}: {row['result']} in "
                                  f"{row['wall_s']:.1f} s, {row['iterations']} it, J = {row['cost']:.9f} "
                                  f"(ours {float(mine.cost_history[-1]):.9f})")

    results["summary"] = summarize(results)
    results["machine"]["load_average_end"] = list(os.getloadavg())
    results["wall_time_s"] = time.perf_counter() - t_start
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(with_provenance(results), indent=2, default=_json_default) + "\n")
    return results


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def summarize(results: dict) -> dict:
    """The targets of issue 11 and the ratios to the peers."""
    summary: dict = {"problems": {}, "head_to_head": {}}
    for row in results["ilqr"]:
        if row["derivatives"] != "symbolic":
            continue
        name = row["problem"]
        s = {"ilqr_median_s": row["median_s"], "ilqr_iterations": row["iterations"], "ilqr_cost": row["cost"]}
        ad = next(r for r in results["ilqr"] if r["problem"] == name and r["derivatives"] == "autodiff")
        s["autodiff_over_symbolic"] = ad["median_s"] / row["median_s"]
        converged = [r for r in results["transcription"] if r["problem"] == name and r.get("available")
                     and r["success"]]
        if converged:
            best = min(converged, key=lambda r: r["cost"])
            s["cost_rel_diff_to_transcription"] = (row["cost"] - best["cost"]) / best["cost"]
        summary["problems"][name] = s
    by = {(r["problem"], r["case"]): r for r in results["head_to_head"]}
    ratios, cpu_ratios, per_it, same = [], [], [], []
    for problem in dict.fromkeys(r["problem"] for r in results["head_to_head"]):
        fddp = by.get((problem, "fddp"))
        semi = by[(problem, "plan_swing semi-implicit")]
        if fddp is None:
            continue
        entry = {"time_ratio[plan_swing semi-implicit / fddp]": semi["median_s"] / fddp["median_s"],
                 "cpu_time_ratio[plan_swing semi-implicit / fddp]": semi["cpu_median_s"]
                 / fddp["cpu_median_s"],
                 "cpu_time_ratio[plan_swing explicit / fddp]": by[(problem, "plan_swing explicit")][
                     "cpu_median_s"] / fddp["cpu_median_s"],
                 "time_ratio[plan_swing explicit / fddp]": by[(problem, "plan_swing explicit")]["median_s"]
                 / fddp["median_s"],
                 "per_iteration_ratio[plan_swing semi-implicit / fddp]": semi["per_iteration_ms"]
                 / fddp["per_iteration_ms"],
                 "cost_rel_diff[semi-implicit vs fddp]": (semi["cost"] - fddp["cost"]) / fddp["cost"]}
        summary["head_to_head"][problem] = entry
        ratios.append(entry["time_ratio[plan_swing semi-implicit / fddp]"])
        cpu_ratios.append(entry["cpu_time_ratio[plan_swing semi-implicit / fddp]"])
        per_it.append(entry["per_iteration_ratio[plan_swing semi-implicit / fddp]"])
        same.append(abs(entry["cost_rel_diff[semi-implicit vs fddp]"]) < 1e-6)
    if ratios:
        summary["targets"] = {
            "max_time_ratio_to_fddp": max(ratios), "target_time_ratio_le_1": max(ratios) <= 1.0,
            "max_cpu_time_ratio_to_fddp": max(cpu_ratios),
            "goal_time_ratio_le_0.5": max(ratios) <= 0.5, "max_per_iteration_ratio_to_fddp": max(per_it),
            "target_per_iteration_le_fddp_at_every_N": max(per_it) <= 1.0,
            "same_optimum_1e-6_everywhere": all(same)}
    else:
        summary["targets"] = {}
    m = results.get("mpc")
    if m:
        summary["targets"].update(mpc_median_ms=m["median_ms"], mpc_p95_ms=m["p95_ms"],
                                  target_mpc_median_le_2ms=m["median_ms"] <= 2.0,
                                  target_mpc_p95_le_5ms=m["p95_ms"] <= 5.0)
    st = results.get("setup")
    if st:
        summary["targets"].update(later_process_setup_s=st["later_process_setup_median_s"],
                                  target_setup_le_1s=st["later_process_setup_median_s"] <= 1.0)
    return summary


def print_table(results: dict) -> None:
    lines = ["", "| problem | solver | iterations | final J | time (median) | per iteration | CPU time | "
             "ratio to FDDP (wall, CPU) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    by = {(r["problem"], r["case"]): r for r in results["head_to_head"]}
    for r in results["head_to_head"]:
        fddp = by.get((r["problem"], "fddp"))
        ratio = (f"{r['median_s'] / fddp['median_s']:.2f}, {r['cpu_median_s'] / fddp['cpu_median_s']:.2f}"
                 if fddp else "-")
        lines.append(f"| {r['problem']} | {r['label']} | {r['iterations']} | {r['cost']:.9f} | "
                     f"{1e3 * r['median_s']:.2f} ms | {r['per_iteration_ms']:.3f} ms | "
                     f"{1e3 * r['cpu_median_s']:.2f} ms | {ratio} |")
    if not results["crocoddyl"]["available"]:
        msg = results["crocoddyl"]["message"]
        lines.append(f"| - | Crocoddyl FDDP | - | - | unavailable: {msg} | - | - |")
    lines += ["", "| problem | derivatives | iterations | time | per iteration | linearize | backward | "
              "forward |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results["ilqr"]:
        pi = r["per_iteration_ms"]
        lines.append(f"| {r['problem']} | {r['derivatives']} | {r['iterations']} | "
                     f"{1e3 * r['median_s']:.2f} ms | "
                     f"{pi['total']:.3f} ms | {pi['linearize']:.3f} ms | {pi['backward']:.3f} ms | "
                     f"{pi['forward']:.3f} ms |")
    for name, sc in results["scaling"].items():
        lines.append(f"\n{name}: solve time ~ N^{sc['exponent_solve_time']:.2f}, per iteration ~ "
                     f"N^{sc['exponent_time_per_iteration']:.2f}")
    m = results.get("mpc")
    if m:
        lines.append(f"\nMPC: {m['updates']} re-plans, median {m['median_ms']:.2f} ms, "
                     f"p95 {m['p95_ms']:.2f} ms, "
                     f"max {m['max_ms']:.2f} ms; iterations median {m['median_iterations']:g}, max "
                     f"{m['max_iterations']}")
    print("\n".join(lines))
    print("\nsummary:", json.dumps(results["summary"], indent=1))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (3 instead of 7; autodiff 1)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"results JSON (default {DEFAULT_OUT})")
    parser.add_argument("--ipopt-time-limit", type=float, default=30.0,
                        help="IPOPT's max_wall_time per solve, s (default 30)")
    parser.add_argument("--no-transcription", action="store_true",
                        help="skip Drake's DirectTranscription solves (minutes)")
    args = parser.parse_args(argv)
    if not (args.ipopt_time_limit > 0 and math.isfinite(args.ipopt_time_limit)):
        parser.error(f"argument --ipopt-time-limit: must be a finite number > 0 s, "
                     f"got {args.ipopt_time_limit}")
    results = run(args.quick, args.out, args.ipopt_time_limit, not args.no_transcription)
    print_table(results)
    print(f"\nwrote {args.out} ({results['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

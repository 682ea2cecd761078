"""How far the paper robot leaps: the largest bar gap crossed by ricochetal brachiation, per motor limit.

    nice -n 10 python benchmarks/ricochetal_reach.py [--limits 0.8,1.2,1.6,2.4] [--start 0.65] [--step 0.05]
                                                     [--previous-spacing 0.4] [--out FILE]

For each torque limit the spacing grows from ``--start`` by ``--step`` until the plan cannot put the hand on
the bar (residual > 0.1 mm, or a link within the bar clearance of a bar) or the Drake ladder-plant simulation
(0.25 ms step, TVLQR through the release, the motors' torque-speed line) misses or touches a bar. Each
spacing is tried warm-started from the last plan, then from the pumping guess (``hybrid/pumping.py``), then
from zero torques with each swing-duration guess of ``--swing-guesses``, until one is caught. The planner
keeps the motors' torque-speed line (``--no-speed-limit``: the torque box alone) and the default bar
clearance. Every attempt is written to the results file as it finishes (partial results survive an
interrupt).

    python benchmarks/ricochetal_reach.py --plot docs/figures/ricochetal_reach.png --results A.json [B.json]

plots finished results instead (attempted spacings per motor limit, caught or not, one panel per start).

    python benchmarks/ricochetal_reach.py --compare-snopt 0.7

solves one leap with SNOPT (Drake's MathematicalProgram, default options) on the same shooting problem and
derivatives as SLSQP, and prints both results (the planner's solver choice, ``docs/beyond.md``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from brach_drake import cli
from brach_drake.hybrid.leap_library import LibraryLeap, problem_key, save_library
from brach_drake.hybrid.pumping import energy_audit
from brach_drake.hybrid.ricochetal import RicochetalOptions, plan_ricochetal
from brach_drake.hybrid.simulate import TrackingGains, simulate_hybrid
from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.provenance import with_provenance
from brach_drake.traverse.plant import LADDER_STATE

_RATES = LADDER_STATE.slice("shoulder_velocities")
RESULTS = Path(__file__).resolve().parent / "results" / "ricochetal_reach.json"


def plot_results(paths: list[Path], figure: Path, target_m: float = 0.75) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records = [json.loads(Path(p).read_text()) for p in paths]
    fig, axes = plt.subplots(1, len(records), figsize=(5 * len(records), 4), constrained_layout=True,
                             squeeze=False)
    for ax, rec in zip(axes[0], records, strict=True):
        for run in rec["runs"]:
            ok = run["caught"]
            ax.plot(run["torque_limit_nm"], run["spacing_m"], "o" if ok else "x", color="g" if ok else "r")
        ax.axhline(2 * PAPER_ROBOT.arm_length_m, color="0.5", ls=":", label="2 L (reach)")
        ax.axhline(target_m, color="k", ls="--", lw=0.8, label=f"target {target_m:g} m")
        ax.plot([], [], "go", label="caught in the ladder plant")
        ax.plot([], [], "rx", label="not planned / missed")
        ax.set_xlabel("motor torque limit (N m)")
        ax.set_ylabel("bar gap (m)")
        ax.set_title(f"start: q0 of a {rec['previous_spacing_m']:g} m gap")
        ax.legend(fontsize=8, loc="lower right")
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=110)
    plt.close(fig)


def compare_snopt(spacing: float, options: RicochetalOptions) -> dict:
    """One two-phase knot-shooting problem (``multiphase_slsqp.KnotShooting``) solved by SLSQP and by SNOPT
    (same finite-difference derivatives), beside the planner (the multi-phase AL-iLQR)."""
    import numpy as np
    from multiphase_slsqp import KnotShooting
    from pydrake.all import AutoDiffXd, ExtractGradient, ExtractValue, MathematicalProgram, SnoptSolver

    from brach_drake.hybrid.ricochetal import ricochetal_problem

    mp_problem = ricochetal_problem(PAPER_ROBOT, spacing, options)
    problem = KnotShooting(mp_problem)
    lo, hi = np.array(problem.bounds()).T
    prog = MathematicalProgram()
    z = prog.NewContinuousVariables(len(lo), "z")
    prog.AddBoundingBoxConstraint(lo, hi, z)

    def term(which):
        def f(zz):
            if zz.dtype != object:
                return np.atleast_1d(problem.evaluate(zz)[which])
            zv, dz = ExtractValue(zz).ravel(), ExtractGradient(zz)
            value = np.atleast_1d(problem.evaluate(zv)[which])
            grad = problem._jacobian(zv, which) @ dz
            return np.array([AutoDiffXd(value[i], grad[i]) for i in range(len(value))])
        return f

    prog.AddCost(lambda zz: term(0)(zz)[0], z)
    prog.AddConstraint(term(1), np.zeros(2), np.zeros(2), z)
    prog.AddConstraint(term(2), np.zeros(1), np.full(1, np.inf), z)
    prog.SetInitialGuess(z, np.clip(problem.initial_guess(), lo, hi))
    start = time.perf_counter()
    result = SnoptSolver().Solve(prog)
    snopt_s = time.perf_counter() - start
    cost, eq, ineq, _ = problem.evaluate(result.GetSolution(z))
    slsqp = problem.solve()
    plan = plan_ricochetal(PAPER_ROBOT, spacing, options)
    return {
        "spacing_m": spacing,
        "load_average": os.getloadavg()[0],
        "snopt": {"result": str(result.get_solution_result()), "wall_time_s": snopt_s, "cost": cost,
                  "hand_residual_m": float(np.hypot(*eq)),
                  "catch_speed_mps": float(np.sqrt(max(options.max_catch_speed_mps**2 - ineq[0], 0.0)))},
        "slsqp": {"result": slsqp.message, "wall_time_s": slsqp.solve_time_s, "cost": slsqp.cost,
                  "hand_residual_m": float(slsqp.catch_errors_m[0]),
                  "catch_speed_mps": float(slsqp.catch_speeds_mps[0])},
        "al_ilqr": {"result": plan.message, "wall_time_s": plan.solve_time_s,
                    "cost": mp_problem.cost(plan.phases, plan.catch_speeds_mps,
                                            mp_problem.catch_speed_weight),
                    "hand_residual_m": float(plan.catch_errors_m[0]),
                    "catch_speed_mps": float(plan.catch_speeds_mps[0])},
    }


def attempt(options: RicochetalOptions, spacing: float, previous_spacing: float, z0) -> tuple[dict, object]:
    """Plan one leap (from ``z0``, else ``options.first_guess``) and simulate it if planned: the record of the
    attempt and the plan."""
    start, cpu = time.perf_counter(), time.process_time()
    plan = plan_ricochetal(PAPER_ROBOT, spacing, options, z0=z0)
    plan_cpu_s = time.process_time() - cpu
    planned = bool(plan.success)
    motor_work, energy_change = energy_audit(PAPER_ROBOT, plan.phases)
    run = {"spacing_m": round(spacing, 4), "planned": planned, "plan_message": plan.message,
           "plan_iterations": plan.iterations,
           "plan_hand_error_m": float(plan.catch_errors_m[0]),
           "plan_catch_speed_mps": float(plan.catch_speeds_mps[0]),
           "plan_min_bar_clearance_m": plan.min_bar_clearance_m,
           "plan_max_shoulder_speed_rad_s": max(float(abs(p.x[:, _RATES]).max()) for p in plan.phases),
           "release_time_s": float(plan.durations_s[0]), "flight_time_s": float(plan.durations_s[1]),
           "plan_solve_time_s": plan.solve_time_s, "plan_cpu_time_s": plan_cpu_s,
           "plan_motor_work_j": motor_work, "plan_energy_change_j": energy_change}
    if planned:
        sim = simulate_hybrid(plan, Ladder((previous_spacing, spacing)), 1,
                              TrackingGains(torque_limit_nm=options.torque_limit_nm), 2.5e-4)
        c = sim.catches[0]
        run.update(caught=bool(sim.caught_all), hand_error_m=c.gap_m, catch_speed_mps=c.speed_mps,
                   max_abs_torque_nm=sim.max_abs_torque_nm, energy_j=sim.motor_work_j(c.time_s),
                   min_bar_clearance_m=sim.min_bar_clearance_m,
                   bar_contact=None if sim.contact is None else vars(sim.contact))
    else:
        run["caught"] = False
    run["wall_time_s"] = time.perf_counter() - start
    return run, plan


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plot", type=cli.out_file, default=None,
                    help="plot --results into this figure and stop")
    ap.add_argument("--results", type=cli.existing_file, nargs="+", default=[RESULTS],
                    help="results files to plot (with --plot)")
    ap.add_argument("--target", type=cli.real(0.3, 2.0), default=0.75,
                    help="the target gap drawn by --plot (m), default 0.75 (0.8 under the speed line)")
    ap.add_argument("--compare-snopt", type=cli.real(0.3, 1.5), default=None, metavar="SPACING",
                    help="solve one leap by SNOPT and SLSQP, print both and stop")
    ap.add_argument("--limits", type=cli.real_list(0.1, 20.0), default=(0.8, 1.2, 1.6, 2.4),
                    help="motor torque limits (N m)")
    ap.add_argument("--start", type=cli.real(0.3, 1.5), default=0.65, help="first spacing (m)")
    ap.add_argument("--step", type=cli.real(0.005, 0.5), default=0.05, help="spacing increment (m)")
    ap.add_argument("--max-spacing", type=cli.real(0.3, 2.0), default=1.2, help="stop here (m)")
    ap.add_argument("--previous-spacing", type=cli.real(0.06, 0.6196, hi_open=True), default=0.4,
                    help="gap to the bar the robot starts from (m)")
    ap.add_argument("--max-iterations", type=cli.integer(1, 5000), default=400,
                    help="AL-iLQR iterations per first guess")
    ap.add_argument("--swing-guesses", type=cli.real_list(0.2, 3.0), default=(),
                    help="swing durations (s) of the zero-torque starts tried after the warm start and the "
                         "pumping guess (default none)")
    ap.add_argument("--no-speed-limit", action="store_true",
                    help="plan with the torque box alone (the simulated motors keep the line)")
    ap.add_argument("--warm", action="store_true",
                    help="try each spacing first from the last caught plan's decisions")
    ap.add_argument("--keep-going", action="store_true",
                    help="go on past a spacing that is not caught, up to --max-spacing")
    ap.add_argument("--library", type=cli.out_file, default=None,
                    help="write the caught leaps (decisions and multipliers) to this leap library (.npz, "
                         "brach_drake/hybrid/leaps.npz is the package's)")
    ap.add_argument("--out", type=cli.out_file, default=RESULTS, help="results file (JSON)")
    args = ap.parse_args()
    if args.library is not None and len(args.limits) != 1:
        ap.error(f"--library: one library holds one problem; give one --limits value, got {args.limits}")
    if args.plot is not None:
        plot_results(args.results, args.plot, args.target)
        return 0
    if args.compare_snopt is not None:
        options = RicochetalOptions(previous_spacing_m=args.previous_spacing,
                                    max_iterations=args.max_iterations)
        print(json.dumps(compare_snopt(args.compare_snopt, options)))
        return 0
    record = {
        "robot": PAPER_ROBOT.name,
        "previous_spacing_m": args.previous_spacing,
        "time_step_s": 2.5e-4,
        "criterion": "plan hand residual < 0.1 mm, bar clearance kept, and caught in the ladder plant "
                     "(gap <= capture radius, no link-bar contact)",
        "speed_limit": not args.no_speed_limit,
        "swing_guesses_s": list(args.swing_guesses),
        "first_guesses": "warm start from the last caught plan, then the pumping guess (hybrid/pumping.py, "
                         "RicochetalOptions.pumping_laws), then zero torques per swing guess",
        "pumping_laws": [vars(law) for law in RicochetalOptions().pumping_laws],
        "steps": [RicochetalOptions().swing_steps, RicochetalOptions().flight_steps],
        "load_average_start": os.getloadavg()[0],
        "runs": [],
        "largest_crossed_m": {},
        "largest_crossed_note": "the largest spacing caught with every smaller one of the sweep caught; "
                                "caught_m: every spacing caught (with --keep-going also past a failure)",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    caught = record["caught_m"] = {f"{limit:g}": [] for limit in args.limits}
    library = []
    for limit in args.limits:
        z, best, spacing, failed = None, None, args.start, False
        while spacing <= args.max_spacing + 1e-9:
            starts = ([("warm", None)] if z is not None and args.warm else []) + [("pumping", None)] + [
                ("zero", g) for g in args.swing_guesses]
            for start_kind, guess in starts:
                options = RicochetalOptions(previous_spacing_m=args.previous_spacing, torque_limit_nm=limit,
                                            max_iterations=args.max_iterations,
                                            speed_limit=not args.no_speed_limit,
                                            first_guess="zero" if start_kind == "zero" else "pumping",
                                            library=False,  # planned from the guesses, never looked up
                                            **({} if guess is None else {"swing_time_guess_s": guess}))
                z0 = z if start_kind == "warm" else None
                run, plan = attempt(options, spacing, args.previous_spacing, z0)
                run.update(torque_limit_nm=limit, start=start_kind, swing_guess_s=guess)
                record["runs"].append(run)
                print(json.dumps(run), flush=True)
                if run["caught"]:
                    break
            if run["caught"]:
                caught[f"{limit:g}"].append(round(spacing, 4))
                if args.library is not None:
                    library.append(LibraryLeap(round(spacing, 4), plan.decisions, plan.multipliers))
                    save_library(args.library, problem_key(PAPER_ROBOT, options), library)
            elif not args.keep_going:
                break
            if run["caught"] and (best is None or not failed):
                best = spacing
            failed = failed or not run["caught"]
            z = plan.decisions if run["caught"] else z
            record["largest_crossed_m"][f"{limit:g}"] = None if best is None else round(best, 4)
            args.out.write_text(json.dumps(with_provenance(record), indent=2))
            spacing += args.step
        record["largest_crossed_m"][f"{limit:g}"] = None if best is None else round(best, 4)
        args.out.write_text(json.dumps(with_provenance(record), indent=2))
    record["load_average_end"] = os.getloadavg()[0]
    args.out.write_text(json.dumps(with_provenance(record), indent=2))
    return 0


if __name__ == "__main__":
    cli.run(main)

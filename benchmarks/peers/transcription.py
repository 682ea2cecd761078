"""Peer 1: Drake's DirectTranscription of the same problem (fixed time step: exactly our explicit Euler step
and our cost), solved by IPOPT or SNOPT."""

from __future__ import annotations

import os
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from brach_drake.model import make_swing_plant
from brach_drake.planning import EulerSwingDynamics

from .problem import SwingProblem, rollout


@dataclass(eq=False)
class Transcription:
    """Drake's DirectTranscription of a problem; decision-variable indices of x (N+1, 6) and u (N, 2)."""

    trajopt: object
    prog: object
    x_index: np.ndarray
    u_index: np.ndarray
    build_s: float

    def guess(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The full decision vector for states x and inputs u (the unused last input is 0)."""
        z = np.zeros(self.prog.num_vars())
        z[self.x_index] = x
        z[self.u_index] = u
        return z

    def total_cost(self, z: np.ndarray) -> float:
        return float(sum(self.prog.EvalBinding(b, z)[0] for b in self.prog.GetAllCosts()))

    def defects(self, z: np.ndarray) -> np.ndarray:
        """The dynamics constraints' values (N, 6), knot by knot (zero on a feasible trajectory)."""
        return np.array([self.prog.EvalBinding(b, z) for b in self.prog.generic_constraints()])


def build_transcription(problem: SwingProblem) -> Transcription:
    """DirectTranscription with a fixed time step of the continuous plant: Drake's constraint is then
    x_{i+1} = x_i + dt f(x_i, u_i) (explicit Euler, eq. 3); cost eq. 2 with the running cost times dt."""
    from pydrake.planning import DirectTranscription

    t0 = time.perf_counter()
    N, dt, c = problem.num_steps, problem.dt_s, problem.cost
    plant = make_swing_plant(problem.params)
    context = plant.CreateDefaultContext()
    trajopt = DirectTranscription(plant, context, N + 1, DirectTranscription.TimeStep(dt),
                                  plant.get_actuation_input_port().get_index())
    prog = trajopt.prog()
    prog.AddBoundingBoxConstraint(problem.x0, problem.x0, trajopt.initial_state())
    prog.AddBoundingBoxConstraint(np.zeros(2), np.zeros(2), trajopt.input(N))  # acts on nothing: pin it
    for i in range(N):
        # Drake's QuadraticErrorCost is (x - x_d)^T W (x - x_d), no factor 1/2: the same form as ours.
        prog.AddQuadraticErrorCost(c.running_scale * c.Q, c.x_ref, trajopt.state(i))
        prog.AddQuadraticErrorCost(c.running_scale * c.R, np.zeros(2), trajopt.input(i))
    prog.AddQuadraticErrorCost(c.Qf, c.x_goal, trajopt.state(N))
    x_index = np.array([prog.FindDecisionVariableIndices(trajopt.state(i)) for i in range(N + 1)])
    u_index = np.array([prog.FindDecisionVariableIndices(trajopt.input(i)) for i in range(N)])
    return Transcription(trajopt, prog, x_index, u_index, time.perf_counter() - t0)


def _iterations_from_log(text: str) -> int | None:
    for pattern in (r"No\. of major iterations\s+(\d+)", r"Number of Iterations\.+:\s*(\d+)"):
        found = re.findall(pattern, text)
        if found:
            return int(found[-1])
    return None


def solve_transcription(tr: Transcription, problem: SwingProblem, solver_name: str, x_init: np.ndarray,
                        u_init: np.ndarray, time_limit_s: float | None = None) -> dict:
    """One solve (these take seconds to minutes; timing noise is small against that)."""
    from pydrake.solvers import CommonSolverOption, IpoptSolver, SnoptSolver, SolverOptions

    solver = {"snopt": SnoptSolver, "ipopt": IpoptSolver}[solver_name]()
    if not solver.available() or not solver.enabled():
        return {"solver": solver_name, "available": False}
    options = SolverOptions()
    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, f"{solver_name}.log")
        options.SetOption(CommonSolverOption.kPrintFileName, log)
        if time_limit_s is not None and solver_name == "ipopt":
            options.SetOption(solver.solver_id(), "max_wall_time", float(time_limit_s))
        t0 = time.perf_counter()
        result = solver.Solve(tr.prog, tr.guess(x_init, u_init), options)
        wall = time.perf_counter() - t0
        text = Path(log).read_text(errors="replace") if os.path.exists(log) else ""
    z = result.GetSolution()
    x, u = z[tr.x_index], z[tr.u_index]
    details = result.get_solver_details()
    if solver_name == "snopt":
        status, status_text = int(details.info), f"SNOPT info {int(details.info)}"
    else:
        status, status_text = int(details.status), details.ConvertStatusToString()
    x_euler = rollout(EulerSwingDynamics(problem.params, problem.dt_s), problem.x0, u)
    return {
        "solver": solver_name, "available": True, "success": bool(result.is_success()),
        "result": str(result.get_solution_result()).split(".")[-1], "status": status,
        "status_text": status_text,
        "wall_s": wall, "iterations": _iterations_from_log(text), "cost": float(result.get_optimal_cost()),
        "cost_ours_on_its_x_u": float(problem.cost.total(x, u)),
        "max_defect": float(np.abs(x_euler - x).max()), "u": u,
    }

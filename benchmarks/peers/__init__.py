"""The iLQR benchmark's problem and its peer solvers (``benchmarks/bench_ilqr.py`` is the runner): the
problem as ``plan_swing`` builds it (:mod:`.problem`), Drake's DirectTranscription (:mod:`.transcription`)
and Crocoddyl's FDDP (:mod:`.crocoddyl_fddp`, optional). ``tests/test_bench_peers.py`` checks that each peer
solves exactly our problem."""

from .crocoddyl_fddp import (
    CROCODDYL_VERSIONS,
    check_crocoddyl,
    crocoddyl_problem,
    crocoddyl_status,
    pinocchio_swing_model,
)
from .problem import SPACING_M, SwingProblem, fit_exponent, new_design, paper_problem, rollout, solve_ours
from .transcription import Transcription, build_transcription, solve_transcription

__all__ = [
    "CROCODDYL_VERSIONS", "SPACING_M", "SwingProblem", "Transcription", "build_transcription",
    "check_crocoddyl", "crocoddyl_problem", "crocoddyl_status", "fit_exponent", "new_design", "paper_problem",
    "pinocchio_swing_model", "rollout", "solve_ours", "solve_transcription",
]

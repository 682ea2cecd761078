"""The swings of a ladder: each swing's geometry, one plan per distinct swing, and the start state."""

from __future__ import annotations

import numpy as np

from ..params import Ladder, RobotParams
from ..planning import plan_swing
from .plant import LEFT, swing_to_ladder

__all__ = ["swing_geometry", "plan_ladder", "initial_ladder_state"]

_KEY_DIGITS = 9  # swings whose geometry agrees to 1 nm share a plan


def swing_geometry(ladder: Ladder, k: int) -> tuple[float, float, tuple[float, float]]:
    """(spacing, height, previous_bar) of swing k (bar k over bar k + 1 to bar k + 2), swing coordinates."""
    n = ladder.num_bars - 2
    if not 0 <= k < n:
        raise ValueError(f"swing {k}: a ladder of {ladder.num_bars} bars has swings 0..{n - 1}")
    s, h = ladder.spacings_m, ladder.heights_m
    return float(s[k + 1]), float(h[k + 1]), (-float(s[k]), -float(h[k]))


def plan_ladder(params: RobotParams, ladder: Ladder, planner=plan_swing, **plan_options) -> list:
    """One plan per swing, solved once per distinct (spacing, height, previous bar) and reused for repeats.

    ``planner`` (default :func:`brach_drake.planning.plan_swing`) is called as
    ``planner(params, spacing, height, previous_bar, **plan_options)``.
    """
    if ladder.num_bars < 3:
        raise ValueError(f"a traverse needs at least 3 bars (one swing); the ladder has {ladder.num_bars}")
    cache: dict = {}
    plans = []
    for k in range(ladder.num_bars - 2):
        spacing, height, prev = swing_geometry(ladder, k)
        key = tuple(round(v, _KEY_DIGITS) for v in (spacing, height, *prev))
        if key not in cache:
            cache[key] = planner(params, spacing, height, prev, **plan_options)
        plans.append(cache[key])
    return plans


def initial_ladder_state(params: RobotParams, ladder: Ladder, plan) -> np.ndarray:
    """The ladder state at rest in swing 0's q0: left hand on bar 1, right hand on bar 0."""
    return swing_to_ladder(params, np.concatenate([plan.q0, np.zeros(3)]), LEFT, ladder.bar_positions[1])

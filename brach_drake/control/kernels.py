"""Compiled kernels of the swing controllers' laws on the nominal model (numba, ``cache=True``).

Like ``swing_kernels.py`` this file is a template, not imported as a module:
:mod:`brach_drake.symbolic_dynamics` appends it to every generated swing module after ``swing_kernels.py``
(whose ``accelerations`` and ``_step`` it calls), and the kernels are reached as
``compiled_swing_dynamics(params).kernels.<name>``.

* :func:`law_torque`: the tracking law of :class:`~brach_drake.control.tvlqr.GainSchedule` (its
  ``torque``): u = clamp(u*_i + K_i (x - x*(t)), +-limit), x* linear between knots, u* and K held, the last
  knot's law past the end.
* :func:`law_rollout`: the nominal Euler model under that law at given times (the MPC's prediction of the
  state where a re-plan starts, and its closed-loop warm start).
"""

# ruff: noqa: F821  (accelerations and _step are defined by swing_kernels.py, which this text follows)

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def law_torque(t, x, bias, t_knots, x_knots, u_knots, K, limit):
    """(u0, u1) of the tracking law at swing time ``t`` acting on the state ``x + bias`` (both (6,); see
    the module docstring)."""
    M = u_knots.shape[0]
    i = np.searchsorted(t_knots, t, side="right") - 1
    u0 = 0.0
    u1 = 0.0
    if i >= M:
        i = M - 1
        for j in range(6):
            e = (x[j] + bias[j]) - x_knots[M, j]
            u0 += K[i, 0, j] * e
            u1 += K[i, 1, j] * e
    else:
        if i < 0:
            i = 0
        w = min(max((t - t_knots[i]) / (t_knots[i + 1] - t_knots[i]), 0.0), 1.0)
        for j in range(6):
            e = (x[j] + bias[j]) - ((1.0 - w) * x_knots[i, j] + w * x_knots[i + 1, j])
            u0 += K[i, 0, j] * e
            u1 += K[i, 1, j] * e
    u0 = min(max(u_knots[i, 0] + u0, -limit), limit)
    u1 = min(max(u_knots[i, 1] + u1, -limit), limit)
    return u0, u1


@njit(cache=True)
def law_rollout(c, dt, semi, x0, bias, times, t_knots, x_knots, u_knots, K, limit, us, x):
    """From ``x0``, len(times) Euler steps of ``dt`` (semi-implicit if ``semi``; ``_step``), step k under
    :func:`law_torque` at ``times[k]`` on the state + ``bias`` (6,); the torques into ``us``
    (len(times), 2), the final state into ``x`` (6). Returns False as soon as a state is not finite (``x`` is
    then that state)."""
    for j in range(6):
        x[j] = x0[j]
    nxt = np.empty(6)
    for k in range(times.shape[0]):
        u0, u1 = law_torque(times[k], x, bias, t_knots, x_knots, u_knots, K, limit)
        us[k, 0] = u0
        us[k, 1] = u1
        _step(c, dt, semi, x, u0, u1, nxt)
        finite = True
        for j in range(6):
            x[j] = nxt[j]
            finite = finite and math.isfinite(nxt[j])
        if not finite:
            return False
    return True

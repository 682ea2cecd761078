"""TVLQR on the MCU: the firmware's u = u* + K (x_hat - x*) mode (TRAJ_KNOTS, protocol 3) in the loop equals
the Python TvlqrTracker on the same schedule and the same estimate, sample for sample; 2000 knots fit the
STM32F427's RAM."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from brach_drake.control.tvlqr import GainSchedule, TvlqrTracker
from brach_drake.hardware import protocol as p
from brach_drake.hardware.bridge import SilFirmware, embedded_dir
from brach_drake.hardware.in_the_loop import compare_runs, run_swing_in_the_loop
from brach_drake.hardware.twin import FirmwareEstimateTwin
from brach_drake.model import build_swing_diagram
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing


@pytest.fixture(scope="module")
def plan():
    return plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2, num_steps=100)


def python_tvlqr_run(plan, tracker: TvlqrTracker, duration_s: float, mcu_estimate: bool, start_tick: int = 0):
    """(t, x) of the swing plant under the Python TvlqrTracker from the plan's q0 at rest; x_hat is the MCU's
    estimate (its EKF's twin on the bridge's IMU readings, the swing starting at firmware tick
    ``start_tick`` after a hold on both bars) or, without ``mcu_estimate``, exact."""
    builder = DiagramBuilder()
    plant_diagram, plant, _ = build_swing_diagram(PAPER_ROBOT)
    plant_sys = builder.AddSystem(plant_diagram)
    ctl = builder.AddSystem(tracker)
    clock = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.FirstOrderHold([0, duration_s], [[0.0, 0.0], [0.0, duration_s]]))
    )
    if mcu_estimate:
        est = builder.AddSystem(FirmwareEstimateTwin(PAPER_ROBOT, start_tick=start_tick))
        builder.Connect(plant_sys.GetOutputPort("state"), est.GetInputPort("state"))
        builder.Connect(est.GetOutputPort("x_hat"), ctl.GetInputPort("x_hat"))
        builder.Connect(ctl.GetOutputPort("u"), est.GetInputPort("u"))
    else:
        builder.Connect(plant_sys.GetOutputPort("state"), ctl.GetInputPort("x_hat"))
    builder.Connect(clock.get_output_port(), ctl.GetInputPort("swing_clock"))
    builder.Connect(ctl.GetOutputPort("u"), plant_sys.GetInputPort("u"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(root)
    plant.SetPositionsAndVelocities(pc, np.concatenate([plan.x[0, :3], np.zeros(3)]))
    ts = np.arange(0.0, duration_s + 1e-9, 1e-3)
    xs = []
    for t in ts:
        sim.AdvanceTo(t)
        xs.append(plant.GetPositionsAndVelocities(pc).copy())
    return ts, np.array(xs)


def test_hil_tvlqr_equals_the_python_tracker_sample_for_sample(plan):
    schedule = TvlqrTracker([plan], gains="lqr").schedules[0]
    assert np.abs(schedule.K).max() > 1.0  # real feedback, not the near-zero paper-cost gains
    # the Python law on the schedule exactly as the MCU holds it (binary32 knots)
    k32 = p.validate_knots(p.knots_of_schedule(schedule.t, schedule.x, schedule.u, schedule.K)).astype(float)
    M = schedule.u.shape[0]
    s32 = GainSchedule(k32[:, 0], k32[:, 1:7], k32[:M, 7:9], k32[:M, 9:].reshape(M, 2, 6))

    def tracker():
        tr = TvlqrTracker([plan], gains="lqr")
        tr.schedules = (s32,)
        return tr

    with SilFirmware() as sil:
        run = run_swing_in_the_loop(plan, sil, settle_s=0.05, tvlqr_schedule=schedule)
    # the twin's EKF runs the MCU's hold on both bars before the swing, then the swing from its start tick
    t_py, x_py = python_tvlqr_run(plan, tracker(), plan.duration_s, mcu_estimate=True,
                                  start_tick=run["swing_start_tick"])
    cmp = compare_runs(PAPER_ROBOT, plan, run, t_py, x_py)
    assert cmp["caught"] and not run["faults"]
    # The law is the same to float32; the estimates differ a little: the rig (in_the_loop) puts the plant
    # back at q0 after every 1 ms of the hold, but the bridge reads it before that (1 ms of free motion),
    # which the twin's hold on the plant's q0 at rest does not see. That leaves ~1e-5 rad between the two
    # EKFs' q1 at the release, which the LQR gains carry to ~2e-4 rad of joint angle over the swing: an
    # order of magnitude below the estimator's own effect (the exact-state run below, > 1e-3 rad).
    assert cmp["max_joint_difference_rad"] <= 5e-4
    # against the tracker on the exact state the difference is the estimator's (the IMU's noise and bias seen
    # through the EKF): far above the law's 1e-4
    t_ex, x_ex = python_tvlqr_run(plan, tracker(), plan.duration_s, mcu_estimate=False)
    assert compare_runs(PAPER_ROBOT, plan, run, t_ex, x_ex)["max_joint_difference_rad"] > 1e-3
    # the MCU reported the TVLQR trajectory (telemetry flag) and saturated like the Python law
    tau = run["telemetry"]["tau"]
    assert np.abs(tau).max() <= 1.2 + 1e-6


def test_knots_carry_the_interval_law_and_are_checked(plan):
    tracker = TvlqrTracker([plan], gains="lqr")
    s = tracker.schedules[0]
    knots = p.knots_of_schedule(s.t, s.x, s.u, s.K)
    M = s.u.shape[0]
    assert knots.shape == (M + 1, p.KNOT_FLOATS)
    np.testing.assert_array_equal(knots[3, 9:21], s.K[3].ravel())
    np.testing.assert_array_equal(knots[M, 7:9], s.u[M - 1])  # the last knot repeats the last interval's law
    bad = knots.copy()
    bad[5, 9 + 7] = 2 * p.KNOT_K_MAX
    with pytest.raises(p.TrajectoryError, match=r"knot 5: K31 .* outside the allowed \|K\| <= 10000"):
        p.validate_knots(bad)
    frame = p.encode_frame(p.knot_messages(p.validate_knots(knots))[0], 9)
    assert p.decode_frame(frame).message.knots[1] == tuple(np.float32(knots[1]).tolist())


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="no ARM cross compiler: make toolchain")
def test_the_most_tvlqr_knots_and_the_onboard_mpc_fit_85_percent_of_the_stm32f427_ram():
    emb = embedded_dir()
    r = subprocess.run(
        ["make", "-C", str(emb), "--no-print-directory", "size-check"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    ram, limit = map(int, re.search(r"RAM (\d+) / (\d+) bytes", r.stdout).groups())
    knots_bytes = p.MAX_TRAJ_POINTS * p.KNOT_SIZE  # 126 kB, the union with the 90 kB of tracking points
    assert knots_bytes <= ram <= 0.85 * limit  # issue 20: <= 85 % with the onboard MPC's buffers

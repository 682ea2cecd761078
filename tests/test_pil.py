"""Processor in the loop: the cross-compiled firmware (embedded/pil, QEMU MPS2 AN386 Cortex-M4F) boots, speaks
the protocol, and swings the Drake plant exactly as the host build does; its measurements are checked
against what they must be (the icount clock against its definition, the stack against its reservation).

`make test` installs qemu-system-arm (embedded/Makefile `qemu`); without it these tests fail, saying so."""

from __future__ import annotations

import numpy as np
import pytest

from brach_drake.hardware import protocol as p
from brach_drake.hardware.bridge import SilFirmware
from brach_drake.hardware.in_the_loop import compare_runs, run_swing_in_the_loop
from brach_drake.hardware.pil import ICOUNT_SHIFT, STACK_RESERVED_BYTES, SYSCLK_HZ, PilFirmware
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing

REST = np.array([np.pi, np.pi, 0.0, 0.0, 0.0, 0.0, 9.81, 35.0, 35.0])
"""sensor vector of the robot hanging still at q = 0 (both arms along the body's shoulder direction)"""


def _hello_exchange(firmware, ticks: int = 40) -> list:
    """HELLO written before tick 3; every frame the MCU sent in ``ticks`` ticks."""
    frame = p.encode_frame(p.Hello(p.PROTOCOL_VERSION, 0, p.PAPER_MODEL), 1)
    got = b""
    for tick in range(ticks):
        if tick == 3:
            firmware.link.write(frame)
        firmware.step(REST)
        got += firmware.link.read_available()
    _, res = p.feed(p.DecoderState(), got)
    return [f.message for f in res.frames]


def test_the_pil_binary_boots_in_qemu_and_answers_hello():
    with PilFirmware() as pil:
        msgs = _hello_exchange(pil)
        m = pil.measurements()
        counts_per_instruction = pil.counts_per_instruction
    with SilFirmware() as sil:
        host_msgs = _hello_exchange(sil)
    # the reset handler ran main(): BOOT first, then the HELLO answered from the emulated Cortex-M4F
    assert isinstance(msgs[0], p.Boot) and msgs[0].version == p.PROTOCOL_VERSION
    replies = [m for m in msgs if isinstance(m, p.HelloReply)]
    assert len(replies) == 1 and replies[0].max_points == p.MAX_TRAJ_POINTS
    # byte for byte what the host build sends (same frames, same ticks: the reply's uptime, the telemetry)
    assert msgs == host_msgs
    # the icount clock: 2**shift ns per instruction, SysTick at the AN386's 25 MHz
    assert counts_per_instruction == pytest.approx(2**ICOUNT_SHIFT * 1e-9 * SYSCLK_HZ, rel=1e-4)
    assert m.tick_instructions.size == 40 and 0 < m.stack_high_water_bytes < STACK_RESERVED_BYTES


@pytest.fixture(scope="module")
def short_plan():
    # 100 knots instead of 300: a third of the upload ticks, which dominate the emulated run's wall time
    return plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2, num_steps=100)


def test_pil_swing_is_caught_and_equals_the_host_build(short_plan):
    with PilFirmware() as pil:
        run = run_swing_in_the_loop(short_plan, pil, settle_s=0.05)
        swing = pil.measurements(since_tick=run["swing_start_tick"])
    with SilFirmware() as sil:
        host = run_swing_in_the_loop(short_plan, sil, settle_s=0.05)
    cmp = compare_runs(PAPER_ROBOT, short_plan, run, host["t"], host["x"])
    assert cmp["caught"] and run["mode"] == "HOLD" and not run["faults"]
    assert cmp["max_joint_difference_rad"] <= 1e-4
    assert run["t"].size == host["t"].size
    # 1 kHz control on the Cortex-M4F: the swing's worst tick within 25 % of 1 ms at 180 MHz (CPI 1.5), and
    # the stack with twice its high water reserved
    assert swing.tick_instructions.size >= 1000 * short_plan.duration_s
    assert 0 < swing.cpu_load_percent(180e6, 1.5) <= 25.0
    assert 0 < 2 * swing.stack_high_water_bytes <= STACK_RESERVED_BYTES


def test_pil_onboard_mpc_equals_the_host_build_within_its_budgets():
    """The onboard MPC on the emulated Cortex-M4F: the swing equals the host build's to 1e-4 rad; re-plans run
    in the background loop, each inside its 40 ms deadline; the 1 kHz step stays within 30 % of 1 ms at
    180 MHz (CPI 1.5) and a step with the slice after it within the 1 ms."""
    from brach_drake.control.tvlqr import DEFAULT_TRACKING_WEIGHTS, lqr_gain_schedule
    from brach_drake.hardware.session import OnboardMpc
    from brach_drake.onboard_mpc import CatchRules, MpcParams

    plan = plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)
    schedule = OnboardMpc(lqr_gain_schedule(plan, DEFAULT_TRACKING_WEIGHTS))
    with PilFirmware() as pil:
        run = run_swing_in_the_loop(plan, pil, settle_s=0.05, tvlqr_schedule=schedule)
        swing = pil.measurements(since_tick=run["swing_start_tick"])
    with SilFirmware() as sil:
        host = run_swing_in_the_loop(plan, sil, settle_s=0.05, tvlqr_schedule=schedule)
    cmp = compare_runs(PAPER_ROBOT, plan, run, host["t"], host["x"])
    assert cmp["caught"] and run["mode"] == "HOLD" and not run["faults"]
    assert cmp["max_joint_difference_rad"] <= 1e-4
    # the re-plans before the catch's predictions begin (they run back to back in the swing's last 0.25 s)
    before = plan.duration_s - CatchRules().horizon_s
    solves = swing.solves(ticks=int(before / 1e-3))
    period = MpcParams().period_ms * 1e-3
    assert len(solves) >= int(before / period) - 1  # a re-plan every 50 ms
    assert max(n for n, _ in solves) <= MpcParams().deadline_ms  # done by its deadline (a slice a tick)
    assert 0 < swing.cpu_load_percent(180e6, 1.5) <= 30.0
    assert swing.loop_load_percent(180e6, 1.5) < 100.0

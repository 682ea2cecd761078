"""The laptop-side MPC over the 115200-baud link (TRAJ_PATCH, protocol 4): the MCU's patch arithmetic against
an independent numpy interpolation (the firmware core through ctypes), the link budget, and swings with the
host-built firmware in the loop: refused patches, patches of the unchanged plan, the MPC undisturbed and
after a push that the MCU's TVLQR alone does not catch."""

from __future__ import annotations

import ctypes
import fcntl
import subprocess

import numpy as np
import pytest

from brach_drake.campaign import hil_pushes as pushes
from brach_drake.control.tvlqr import DEFAULT_TRACKING_WEIGHTS, lqr_gain_schedule
from brach_drake.hardware import patch as pt
from brach_drake.hardware import protocol as p
from brach_drake.hardware.bridge import SilFirmware, embedded_dir
from brach_drake.hardware.in_the_loop import compare_runs, run_swing_in_the_loop
from brach_drake.hardware.interface import Send
from brach_drake.hardware.link_mpc import LinkMpc, LinkMpcOptions
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import plan_swing

MISSED_SEED = 1
"""A push of the in-the-loop push campaign (brach_drake.campaign.hil_pushes) that the MCU's TVLQR alone
misses (23.5 mm from the bar at T)."""


@pytest.fixture(scope="module")
def plan():
    return plan_swing(PAPER_ROBOT, 0.4, torque_limit_nm=1.2)


@pytest.fixture(scope="module")
def schedule(plan):
    return lqr_gain_schedule(plan, DEFAULT_TRACKING_WEIGHTS)


@pytest.fixture(scope="module")
def knots(schedule):
    return p.validate_knots(p.knots_of_schedule(schedule.t, schedule.x, schedule.u, schedule.K))


# ------------------------------------------------------------------------------------ the MCU's arithmetic
class _Traj(ctypes.Structure):
    """bd_traj_t (embedded/firmware/traj.h): the union's TVLQR arrays, then the bookkeeping."""

    _fields_ = [
        ("ref", ctypes.c_float * (9 * p.MAX_TRAJ_POINTS)),
        ("gain", ctypes.c_float * (12 * p.MAX_TRAJ_POINTS)),
        ("n_expected", ctypes.c_uint16),
        ("n_received", ctypes.c_uint16),
        ("crc", ctypes.c_uint16),
        ("flags", ctypes.c_uint8),
        ("uploading", ctypes.c_uint8),
        ("valid", ctypes.c_uint8),
        ("patched", ctypes.c_uint8),
        ("cursor", ctypes.c_uint16),
    ]


@pytest.fixture(scope="module")
def fw():
    emb = embedded_dir()
    (emb / "build").mkdir(exist_ok=True)
    with open(emb / "build" / ".sil-build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        cmd = ["make", "-C", str(emb), "--no-print-directory", "lib"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    so = ctypes.CDLL(str(emb / "build" / "host" / "libbdfw.so"))
    u8, u16, vp = ctypes.c_uint8, ctypes.c_uint16, ctypes.c_void_p
    so.bd_traj_begin.argtypes = [vp, u16, u8, vp]
    so.bd_traj_knots.argtypes = [vp, u16, u8, vp, vp]
    so.bd_traj_end.argtypes = [vp, u16, u16, vp]
    so.bd_traj_patch.argtypes = [vp, u16, u16, u8, u8, vp, vp]
    return so


def _upload(fw, knots) -> _Traj:
    t, d = _Traj(), ctypes.c_uint32()
    assert fw.bd_traj_begin(ctypes.byref(t), len(knots), p.TRAJ_FLAG_TVLQR, ctypes.byref(d)) == 0
    for i in range(0, len(knots), 2):
        block = np.ascontiguousarray(knots[i : i + 2], dtype=np.float32)
        assert fw.bd_traj_knots(ctypes.byref(t), i, len(block), block.ctypes.data, ctypes.byref(d)) == 0
    assert fw.bd_traj_end(ctypes.byref(t), len(knots), p.trajectory_crc(knots), ctypes.byref(d)) == 0
    return t


def _held(t: _Traj, n: int) -> np.ndarray:
    """The (n, 21) knots as the MCU holds them."""
    ref = np.frombuffer(t.ref, dtype=np.float32).reshape(-1, 9)[:n]
    gain = np.frombuffer(t.gain, dtype=np.float32).reshape(-1, 12)[:n]
    return np.hstack([ref, gain])


def _patch(fw, t: _Traj, msg: p.TrajPatch, min_knot: int = 0) -> tuple[int, int]:
    pts = np.ascontiguousarray(msg.points, dtype=np.float32)
    d = ctypes.c_uint32()
    args = (min_knot, msg.first_knot, msg.stride, len(msg.points), pts.ctypes.data)
    err = fw.bd_traj_patch(ctypes.byref(t), *args, ctypes.byref(d))
    return err, d.value


def test_mcu_patch_equals_numpy_interpolation_and_never_touches_k(fw, knots):
    n = len(knots)
    t = _upload(fw, knots)
    before = _held(t, n).copy()
    np.testing.assert_array_equal(before, knots)
    rng = np.random.default_rng(3)
    first, stride = 40, 5
    idx = first + stride * np.arange(7)
    pts = knots[idx, 1:9] + rng.normal(0.0, 0.2, (7, 8)).astype(np.float32)
    msg = p.TrajPatch(first, stride, tuple(tuple(map(float, r)) for r in pts))
    assert _patch(fw, t, msg) == (0, 0)
    after = _held(t, n)
    # independent truth: numpy's linear interpolation in the knots' times, in double
    want = before.astype(float)
    span = np.arange(idx[0], idx[-1] + 1)
    for c in range(8):
        want[span, 1 + c] = np.interp(before[span, 0], before[idx, 0], pts[:, c].astype(float))
    np.testing.assert_allclose(after, want, rtol=0, atol=2e-6)
    assert np.abs(after[span, 1:9] - before[span, 1:9]).max() > 0.1  # the patch did change the references
    np.testing.assert_array_equal(after[:, 9:], before[:, 9:])  # K: bit for bit
    np.testing.assert_array_equal(after[:, 0], before[:, 0])  # t
    np.testing.assert_array_equal(after[: idx[0]], before[: idx[0]])
    np.testing.assert_array_equal(after[idx[-1] + 1 :], before[idx[-1] + 1 :])
    # the host's mirror of the MCU's knots is the MCU's arithmetic, bit for bit
    np.testing.assert_array_equal(pt.apply_patch(before, msg), after)
    assert t.patched == 1


@pytest.mark.parametrize(
    "first, stride, count, bad, min_knot, code, detail",
    [
        (40, 5, 3, None, 41, p.ErrorCode.PATCH_PAST, 41),  # knot 40 passed (or running) in the swing
        (40, 0, 3, None, 0, p.ErrorCode.RANGE, 1),  # stride 0
        (290, 5, 4, None, 0, p.ErrorCode.RANGE, 2),  # 290 + 3 x 5 = 305 > knot 300
        (301, 1, 1, None, 0, p.ErrorCode.RANGE, 0),  # first_knot beyond the knots
        (40, 5, 3, (1, 4, np.nan), 0, p.ErrorCode.NOT_FINITE, 3 + 8 + 4),
        (40, 5, 3, (2, 0, 7.5), 0, p.ErrorCode.RANGE, 3 + 16),  # |q1*| > 7 rad
        (40, 5, 3, (0, 7, 10.5), 0, p.ErrorCode.RANGE, 3 + 7),  # |u3*| > 10 N m
    ],
)
def test_a_bad_patch_is_refused_whole(fw, knots, first, stride, count, bad, min_knot, code, detail):
    n = len(knots)
    t = _upload(fw, knots)
    pts = np.zeros((count, 8))
    if bad is not None:
        pts[bad[0], bad[1]] = bad[2]
    msg = p.TrajPatch(first, stride, tuple(tuple(r) for r in pts))
    assert _patch(fw, t, msg, min_knot) == (code, detail)
    np.testing.assert_array_equal(_held(t, n), knots)
    assert t.patched == 0
    if code != p.ErrorCode.PATCH_PAST:  # the host refuses it before sending, naming the field
        with pytest.raises(p.TrajectoryError, match="TRAJ_PATCH"):
            p.check_patch(msg, n)


# ------------------------------------------------------------------------------------------- the budget
def test_link_budget_refuses_what_115200_baud_cannot_carry(plan, schedule):
    mpc = LinkMpc(plan, schedule)
    b = mpc.budget
    assert mpc.stride == 5 and b.points == 11 and b.frames == 2  # 100 ms on the 10.3 ms grid: 7 + 5 points
    assert b.bytes_per_s == 20 * (pt.frame_wire_bytes(7) + pt.frame_wire_bytes(5)) <= 0.9 * 11520
    dt = plan.duration_s / plan.u.shape[0]
    with pytest.raises(ValueError, match=r"bytes/s exceeds 0.9 of the 11520 bytes/s of 115200 baud"):
        LinkMpc(plan, schedule, options=LinkMpcOptions(grid_s=dt))  # every knot: (u*, x*) at 484 knots/s
    with pytest.raises(ValueError, match=r"must be in \(0.0, 20.0\]"):
        LinkMpcOptions(rate_hz=25.0)
    with pytest.raises(ValueError, match=r"patches would arrive after their first knot"):
        LinkMpc(plan, schedule, options=LinkMpcOptions(latency_s=0.03))
    with pytest.raises(ValueError, match=r"longer than the re-plan period 50.0 ms"):
        LinkMpc(plan, schedule, options=LinkMpcOptions(latency_s=0.07))
    fast = LinkMpc(plan, schedule, options=LinkMpcOptions(grid_s=dt, rate_hz=5.0, baudrate=921600))
    assert fast.stride == 1 and fast.budget.fraction < 0.5  # what a 921600-baud module would carry


# --------------------------------------------------------------------------------------- in the loop
@pytest.fixture(scope="module")
def plain(plan, schedule):
    """The undisturbed swing of the MCU's TVLQR alone (uploaded knots only)."""
    return _run(plan, schedule)


def _run(plan, schedule, link_mpc=None, disturb=None):
    with SilFirmware() as sil:
        run = run_swing_in_the_loop(
            plan, sil, settle_s=0.05, tvlqr_schedule=schedule, disturb=disturb, link_mpc=link_mpc
        )
    return run, compare_runs(PAPER_ROBOT, plan, run, run["t"], run["x"])


class _PatchProbe:
    """In place of a LinkMpc: at swing time 0.1 s, patches the MCU must refuse (a passed knot, stride 0,
    beyond the last knot, NaN), then every 50 ms the uploaded references of the next 7 knots unchanged
    (stride 1)."""

    def __init__(self, knots):
        self.knots, self.sent, self.t0 = knots, [], None

    def on_tick(self, session):
        tel = session.status.telemetry
        if tel is None or tel.mode != p.Mode.SWING:
            return
        k = tel.traj_index
        if not self.sent and tel.swing_time_s >= 0.1:
            nan = (float("nan"),) + (0.0,) * 7
            for msg in (
                p.TrajPatch(k, 1, (tuple(map(float, self.knots[k, 1:9])),)),
                p.TrajPatch(k + 10, 0, ((0.0,) * 8,) * 2),
                p.TrajPatch(len(self.knots) - 2, 5, ((0.0,) * 8,) * 2),
                p.TrajPatch(k + 10, 1, (nan,)),
            ):
                self.sent.append((msg, session.submit(Send(msg))))
        elif self.sent and tel.swing_time_s >= 0.1 + 0.05 * (len(self.sent) - 3) and k + 22 < len(self.knots):
            # 20 ms on the wire: start 15 knots (31 ms) ahead
            msg = pt.patch_messages(self.knots[:, 1:9], 0, list(range(k + 15, k + 22)))[0]
            self.sent.append((msg, session.submit(Send(msg))))
        self.results = [session.status.result(serial) for _, serial in self.sent]

    def summary(self, *_):
        return {}


def test_refused_and_unchanged_patches_change_nothing_in_the_loop(plan, schedule, knots, plain):
    plain, c_plain = plain
    probe = _PatchProbe(knots)
    run, c = _run(plan, schedule, link_mpc=probe)
    codes = [r.message.split(": ")[1].split(" ")[0] if not r.ok else "ACK" for r in probe.results]
    assert codes[:4] == ["PATCH_PAST", "RANGE", "RANGE", "NOT_FINITE"], codes
    assert len(codes) >= 10 and set(codes[4:]) == {"ACK"}, codes
    assert "detail = 1" in probe.results[1].message and "detail = 2" in probe.results[2].message
    assert c["caught"] and c_plain["caught"]
    n = min(len(run["t"]), len(plain["t"]))
    np.testing.assert_array_equal(run["x"][:n], plain["x"][:n])  # the same swing, to the bit


def test_mpc_swing_undisturbed_and_after_a_push_tvlqr_misses(plan, schedule, plain):
    plain, c_plain = plain
    mpc = LinkMpc(plan, schedule)
    run, c = _run(plan, schedule, link_mpc=mpc)
    s = run["link_mpc"]
    assert c["caught"] and c_plain["caught"] and not run["faults"]
    assert s["replans"] >= 10 and not s["nacks"]
    # every byte the host sent in the swing, patches and heartbeats, fits the 115200-baud link
    cap = mpc.budget.capacity_bytes_per_s
    assert 0.5 * cap < run["swing_tx_bytes_per_s"] <= cap
    # undisturbed, the re-plans from the telemetry state keep the swing close to the uploaded plan's run
    inside = plain["t"] <= plan.duration_s
    n = int(inside.sum())
    assert np.abs(run["x"][:n, :3] - plain["x"][:n, :3]).max() < 0.08
    # not worse than the plain run by more than 2 mm (with the IMU model's noise and bias in the bridge,
    # protocol 5, the plain run ends 2.3 mm off and the re-planned one 0.3 mm)
    assert c["final_hand_error_m"] < c_plain["final_hand_error_m"] + 2e-3
    disturb = pushes.push_disturbance(MISSED_SEED)
    _, c_push = _run(plan, schedule, disturb=disturb)
    _, c_push_mpc = _run(plan, schedule, link_mpc=LinkMpc(plan, schedule), disturb=disturb)
    assert not c_push["caught"] and c_push["final_hand_error_m"] > PAPER_ROBOT.capture_radius_m
    assert c_push_mpc["caught"], c_push_mpc


def test_patch_frames_chain_through_shared_points_and_cover_the_window(knots):
    idx = pt.patch_knots(3, len(knots), 5, 54)
    assert idx == list(range(3, 59, 5)) and idx[-1] >= 3 + 54
    frames = pt.split_into_frames(idx)
    assert frames == [(3, 5, 7), (33, 5, 6)]  # frame 2 starts on frame 1's last point
    # near the end of the swing the window is cut at the last knot, which is then a patch point
    assert pt.patch_knots(292, len(knots), 5, 54) == [292, 297, 300]
    assert pt.split_into_frames([292, 297, 300]) == [(292, 5, 2), (297, 3, 2)]
    values = np.arange(8 * 59, dtype=float).reshape(59, 8) * 1e-3 + knots[:59, 1:9]
    held = knots
    for msg in pt.patch_messages(values[3:], 3, idx):
        held = pt.apply_patch(held, msg)
    np.testing.assert_allclose(held[idx, 1:9], values[idx], atol=1e-6)
    # every knot between the first and last point lies on the line through its two neighbouring points
    for c in range(8):
        line = np.interp(knots[3:54, 0], knots[idx, 0], values[idx, c])
        np.testing.assert_allclose(held[3:54, 1 + c], line, atol=2e-6)

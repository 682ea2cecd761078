"""The console's state machine: which buttons are enabled, what each does, and the session log.

:class:`OperatorConsole` knows nothing of Meshcat or of the browser. It drives a :class:`Driver` (the robot
behind it: see :mod:`brach_drake.console.driver`), reads the telemetry and the results of the requests it
made, and writes every action and its result to ``session.jsonl`` (:class:`SessionLog`). The web layer
calls :meth:`OperatorConsole.press` for each button click (from any browser tab: they all share this one
object), :meth:`OperatorConsole.select` when a slider moves, :meth:`OperatorConsole.tick` once per loop,
and shows :meth:`OperatorConsole.view`.

Safety rules of the console (the MCU enforces its own, ``embedded/PROTOCOL.md``):

* ``Stop`` is always enabled and always sent when there is a link (during a swing the MCU completes the
  catch first, then ramps the torques to zero: mode IDLE, motors off).
* When the link is down (the port failed, a request timed out, or no telemetry for ``silence_s``) or the
  MCU was reset, every button but ``Connect`` and ``Stop`` is disabled until a ``Connect`` succeeds.
* ``Start swing`` is enabled only in READY with the selected plan on the MCU, and is refused while a swing
  runs or a start is on its way, whichever tab asks.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from ..hardware import protocol as p
from ..kinematics import hand_position
from ..params import PAPER_ROBOT, RobotParams

CONNECT = "Connect"
UPLOAD = "Upload trajectory"
MOVE = "Move to initial"
START = "Start swing"
STOP = "Stop"
CLEAR_FAULT = "Clear fault"
GRIPPERS = {
    "Open left gripper": (p.Hand.LEFT, False),
    "Close left gripper": (p.Hand.LEFT, True),
    "Open right gripper": (p.Hand.RIGHT, False),
    "Close right gripper": (p.Hand.RIGHT, True),
}
BUTTONS = (STOP, CONNECT, UPLOAD, MOVE, START, *GRIPPERS, CLEAR_FAULT)
"""Every button, in the order the page shows them: ``Stop`` first, so it never moves; ``Clear fault`` leaves
the MCU's FAULT mode."""

ALPHA_RANGE = (0.0, 1.0, 0.05)
"""The u_task weight alpha: lowest and highest the MCU accepts, and the page's slider step."""

MCU_CONTROLLERS = ("pid", "pid_iol")
"""The tracking controllers the firmware runs: u_config alone (alpha = 0) or u_config + alpha u_task."""

_REPLY = {"": "ACK", "NackError": "NACK", "LinkTimeoutError": "TIMEOUT"}
_PLOT_POINTS = 400


class Driver(Protocol):
    """The robot behind the console; every request returns at once with a serial (its result comes later
    from ``poll()``)."""

    is_open: bool

    def open(self) -> None: ...
    def close(self) -> None: ...
    def connect(self) -> int: ...
    def upload(self, points: np.ndarray, plan) -> int: ...
    def move_to_initial(self, duration_s: float, swing_hand: int) -> int: ...
    def start_swing(self, alpha: float) -> int: ...
    def stop(self) -> int: ...
    def gripper(self, hand: int, close: bool) -> int: ...
    def clear_fault(self) -> int: ...
    def poll(self) -> DriverUpdate: ...


@dataclass(frozen=True)
class DriverUpdate:
    """What happened since the last poll.

    Attributes:
        time_s: the driver's clock (simulated time in the loop, wall-clock time on the robot).
        telemetry: the new telemetry frames, oldest first.
        results: finished requests (:class:`~brach_drake.hardware.interface.Result`-like: serial, ok, error,
            message).
        error: set when the link itself failed; the driver has closed it.
    """

    time_s: float
    telemetry: tuple = ()
    results: tuple = ()
    error: str | None = None


def strict_json(obj) -> str:
    """``obj`` as RFC 8259 JSON: a NaN or infinite float becomes its name as a string ("nan", "inf"), never
    a bare ``NaN`` that ``JSON.parse`` rejects."""

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return repr(float(x))
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return json.dumps(clean(obj), allow_nan=False)


def check_alpha(alpha) -> float:
    """``alpha`` as a float if the MCU accepts it (``ALPHA_RANGE``), else ValueError naming it."""
    lo, hi, _ = ALPHA_RANGE
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not lo <= alpha <= hi:
        raise ValueError(f"alpha = {alpha!r}: the MCU accepts {lo} <= alpha <= {hi}")
    return float(alpha)


class SessionLog:
    """``session.jsonl``: one strict-JSON object a line, appended and flushed at once; the last lines in
    memory. Safe to write from several threads (the console's loop and its HTTP server)."""

    def __init__(self, path: str | os.PathLike, keep: int = 200):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - kept open for the session
        self.recent: deque[dict] = deque(maxlen=keep)
        self.count = 0
        """lines written by this session"""
        self._lock = threading.Lock()

    def write(self, event: str, time_s: float, **fields) -> dict:
        entry = {
            "wall_time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds"),
            "time_s": round(float(time_s), 4),
            "event": event,
            **fields,
        }
        line = strict_json(entry)
        entry = json.loads(line)
        with self._lock:
            self._file.write(line + "\n")
            self._file.flush()
            self.recent.append(entry)
            self.count += 1
        return entry

    def tail(self, n: int) -> list[dict]:
        """The last ``n`` lines (at most the ``keep`` in memory)."""
        with self._lock:
            return list(self.recent)[-n:] if n > 0 else []

    @property
    def closed(self) -> bool:
        return self._file.closed

    def close(self) -> None:
        self._file.close()


@dataclass
class _Swing:
    """The swing in progress (or the last one): desired points and the telemetry received during it."""

    points: np.ndarray
    target_bar: np.ndarray
    spacing_m: float
    controller: str
    alpha: float
    t: list = field(default_factory=list)
    q: list = field(default_factory=list)
    v: list = field(default_factory=list)
    outcome: dict | None = None


class InlineExecutor(Executor):
    """Runs each submitted call at once (tests, and planners that are instant)."""

    def submit(self, fn, /, *args, **kwargs):
        """Call ``fn(*args, **kwargs)`` now; a Future holding its result or its exception."""
        f: Future = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except Exception as e:  # noqa: BLE001 - handed to the future's reader
            f.set_exception(e)
        return f


class OperatorConsole:
    """The console's logic (see the module docstring).

    Args:
        driver: the robot (:class:`Driver`).
        log: the session log.
        planner: ``planner(spacing_m) -> SwingPlan``, the swing to the bar ``spacing_m`` ahead.
        executor: where plans are solved (a thread pool keeps the link alive while iLQR runs).
        params: the robot (capture radius, kinematics of the catch check).
        spacing_m, alpha: the initial selection (alpha = 0: ``pid``; > 0: ``pid_iol``).
        swing_hand: the hand that swings (:class:`~brach_drake.hardware.protocol.Hand`).
        homing_s: duration of MOVE_TO_INITIAL (s).
        silence_s: no telemetry for this long (driver time) means the link is down.
        known_plans: plans solved already, by spacing (m).
    """

    def __init__(
        self,
        driver: Driver,
        log: SessionLog,
        planner: Callable[[float], object],
        executor: Executor | None = None,
        params: RobotParams = PAPER_ROBOT,
        spacing_m: float = 0.4,
        alpha: float = 0.0,
        swing_hand: int = p.Hand.RIGHT,
        homing_s: float = 1.0,
        silence_s: float = 0.5,
        known_plans: dict | None = None,
    ):
        check_alpha(alpha)
        if not (0.1 <= homing_s <= 10.0):
            raise ValueError(f"homing_s = {homing_s}: the MCU accepts 0.1..10 s")
        if not silence_s > 0:
            raise ValueError(f"silence_s = {silence_s}: must be > 0 s")
        self.driver = driver
        self.log = log
        self.planner = planner
        self.executor = executor or InlineExecutor()
        self.params = params
        self.swing_hand = int(swing_hand)
        self.homing_s = homing_s
        self.silence_s = silence_s
        self.time_s = 0.0
        self.spacing_m = round(float(spacing_m), 4)
        self.alpha = round(float(alpha), 3)
        self.session_open = False
        self.link_message = "not connected: press Connect"
        self.telemetry: p.Telemetry | None = None
        self.last_telemetry_s = -math.inf
        self.pending: dict[int, str] = {}
        self.plans: dict[float, Future] = {}
        for spacing, plan in (known_plans or {}).items():
            self.plans[round(float(spacing), 6)] = InlineExecutor().submit(lambda plan=plan: plan)
        self.upload_waiting: float | None = None
        """spacing of a plan being solved that is uploaded as soon as it is ready"""
        self.uploaded = None
        self.uploaded_points: np.ndarray | None = None
        self._to_upload = None
        self.swing: _Swing | None = None
        self.start_pending = False
        self._plan(self.spacing_m)

    # -- selection -----------------------------------------------------------------------------
    @property
    def controller(self) -> str:
        return MCU_CONTROLLERS[0] if self.alpha == 0.0 else MCU_CONTROLLERS[1]

    def _plan(self, spacing_m: float) -> Future:
        key = round(float(spacing_m), 6)
        if key not in self.plans:
            self.plans[key] = self.executor.submit(self.planner, key)
        return self.plans[key]

    def select(self, spacing_m: float | None = None, alpha: float | None = None) -> None:
        """Choose the swing (distance to the next bar, m) and the controller's u_task weight
        (``ALPHA_RANGE``); a value that is not a finite number in range raises ValueError and changes
        nothing (the web layer checks the panel's ranges before it calls this)."""
        if spacing_m is not None and (isinstance(spacing_m, bool) or not isinstance(spacing_m, (int, float))
                                      or not math.isfinite(spacing_m) or spacing_m <= 0):
            raise ValueError(f"spacing_m = {spacing_m!r}: a finite distance > 0 m is required")
        if alpha is not None:
            check_alpha(alpha)
        changes = {}
        if spacing_m is not None and round(float(spacing_m), 4) != round(self.spacing_m, 4):
            self.spacing_m = round(float(spacing_m), 4)  # planned at Upload: a dragged slider queues nothing
            changes["spacing_m"] = self.spacing_m
        if alpha is not None and round(float(alpha), 3) != self.alpha:
            self.alpha = round(float(alpha), 3)
            changes.update(alpha=self.alpha, controller=self.controller)
        if changes:
            self.log.write("select", self.time_s, **changes)

    # -- state ---------------------------------------------------------------------------------
    @property
    def mode(self) -> p.Mode | None:
        return None if self.telemetry is None else p.Mode(self.telemetry.mode)

    @property
    def link_ok(self) -> bool:
        return (
            self.driver.is_open
            and self.session_open
            and self.time_s - self.last_telemetry_s <= self.silence_s
        )

    @property
    def swinging(self) -> bool:
        return self.start_pending or self.mode == p.Mode.SWING

    def _trajectory_on_mcu(self) -> bool:
        return (
            self.telemetry is not None
            and bool(self.telemetry.flags & p.TelemetryFlag.TRAJ_VALID)
            and self.uploaded is not None
        )

    def _busy(self, *labels: str) -> bool:
        return any(v in labels for v in self.pending.values())

    def enabled(self) -> frozenset[str]:
        """The buttons that do something now (``Stop`` always)."""
        on = {STOP}
        mode = self.mode
        if not self._busy(CONNECT) and not (self.link_ok and mode in (p.Mode.HOMING, p.Mode.SWING)):
            on.add(CONNECT)
        if not self.link_ok:
            return frozenset(on)
        if mode == p.Mode.FAULT:
            on.add(CLEAR_FAULT)
        planning = self.upload_waiting is not None or self._busy(UPLOAD)
        if mode in (p.Mode.IDLE, p.Mode.READY, p.Mode.HOLD, p.Mode.FAULT) and not planning:
            on.add(UPLOAD)
        if mode in (p.Mode.IDLE, p.Mode.READY, p.Mode.HOLD) and self._trajectory_on_mcu() and not planning:
            on.add(MOVE)
        if (
            mode == p.Mode.READY
            and self._trajectory_on_mcu()
            and not planning
            and not self.swinging
            and round(self.uploaded.spacing_m, 6) == round(self.spacing_m, 6)
        ):
            on.add(START)
        if mode != p.Mode.SWING:
            on.update(name for name, (_, close) in GRIPPERS.items() if close)
        if mode in (p.Mode.IDLE, p.Mode.READY, p.Mode.HOLD):
            on.update(name for name, (_, close) in GRIPPERS.items() if not close)
        return frozenset(on)

    # -- buttons -------------------------------------------------------------------------------
    def press(self, button: str) -> bool:
        """One click on ``button``; returns whether it was acted on (a refusal is logged with its reason)."""
        if button not in BUTTONS:
            raise ValueError(f"unknown button {button!r}; the buttons are {', '.join(BUTTONS)}")
        self.log.write("press", self.time_s, button=button)
        if button not in self.enabled():
            self.log.write("refused", self.time_s, button=button, reason=self._why_disabled(button))
            return False
        try:
            return self._act(button)
        except p.ProtocolError as e:
            self._link_down(f"{type(e).__name__}: {e}")
            self.log.write("result", self.time_s, button=button, ok=False, reply=type(e).__name__,
                           message=str(e))
            return False

    def _why_disabled(self, button: str) -> str:
        if not self.link_ok:
            return f"link down ({self.link_message})"
        if button == START and self.swinging:
            return "a swing is already running"
        if button == START and self.uploaded is not None and round(self.uploaded.spacing_m, 6) != round(
            self.spacing_m, 6
        ):
            return f"the MCU holds the {self.uploaded.spacing_m} m swing, {self.spacing_m} m is selected"
        if self.upload_waiting is not None or self._busy(UPLOAD):
            return "a trajectory is being planned or uploaded"
        if button in (MOVE, START) and not self._trajectory_on_mcu():
            return "no trajectory on the MCU: upload one"
        return f"not allowed in mode {self.mode.name if self.mode is not None else 'unknown'}"

    def _send(self, button: str, serial: int) -> bool:
        self.pending[serial] = button
        return True

    def _act(self, button: str) -> bool:
        d = self.driver
        if button == CONNECT:
            if not d.is_open:
                d.open()
            return self._send(button, d.connect())
        if button == STOP:
            if not d.is_open:
                self.log.write(
                    "result", self.time_s, button=button, ok=False, reply="NO_LINK",
                    message="no link to the MCU: it stops on its own once its link timeout expires "
                    "(mode FAULT, torques ramped to zero, grippers kept closed)",
                )
                return False
            self.upload_waiting = None
            return self._send(button, d.stop())
        if button == UPLOAD:
            future = self._plan(self.spacing_m)
            if future.done():
                return self._upload(future)
            self.upload_waiting = round(self.spacing_m, 6)
            self.log.write("planning", self.time_s, spacing_m=self.spacing_m)
            return True
        if button == MOVE:
            return self._send(button, d.move_to_initial(self.homing_s, self.swing_hand))
        if button == START:
            self.start_pending = True
            return self._send(button, d.start_swing(self.alpha))
        if button == CLEAR_FAULT:
            return self._send(button, d.clear_fault())
        hand, close = GRIPPERS[button]
        return self._send(button, d.gripper(hand, close))

    def _upload(self, future: Future) -> bool:
        from ..hardware.session import plan_to_points

        try:
            plan = future.result()
            points = plan_to_points(plan, self.params)
        except (ValueError, RuntimeError) as e:
            self.log.write("result", self.time_s, button=UPLOAD, ok=False, reply="PLAN_FAILED",
                           message=str(e))
            return False
        self._to_upload = (plan, points)
        return self._send(UPLOAD, self.driver.upload(points, plan))

    # -- the loop ------------------------------------------------------------------------------
    def tick(self) -> None:
        """Read what the driver has (telemetry, results, link errors) and act on it."""
        if self.upload_waiting is not None and self.plans[self.upload_waiting].done():
            key, self.upload_waiting = self.upload_waiting, None
            if key == round(self.spacing_m, 6) and self.link_ok:
                self._upload(self.plans[key])
            else:
                why = "link down" if not self.link_ok else f"{self.spacing_m} m selected meanwhile"
                self.log.write("result", self.time_s, button=UPLOAD, ok=False, reply="NOT_SENT",
                               message=f"the {key} m plan is ready but was not uploaded: {why}")
        if not self.driver.is_open:
            up = self.driver.poll()  # the error that closed it, once
            if up.error is not None:
                self._link_down(up.error)
            return
        up = self.driver.poll()
        self.time_s = up.time_s
        for frame in up.telemetry:
            self._on_telemetry(frame)
        for r in up.results:
            self._on_result(r)
        if up.error is not None:
            self._link_down(up.error)
        elif self.session_open and self.time_s - self.last_telemetry_s > self.silence_s:
            self._link_down(f"no telemetry for {self.time_s - self.last_telemetry_s:.2f} s")

    def _link_down(self, why: str) -> None:
        if self.session_open or self.link_message != why:
            self.log.write("link", self.time_s, state="down", message=why)
        self.session_open = False
        self.link_message = why
        if not self.driver.is_open:
            self.pending.clear()
            self.start_pending = False

    def _on_result(self, r) -> None:
        button = self.pending.pop(r.serial, None)
        if button is None:
            return
        reply = _REPLY.get(r.error, r.error) if not r.ok else "ACK"
        entry = {"button": button, "ok": bool(r.ok), "reply": reply}
        if r.message:
            entry["message"] = r.message
        if button == CONNECT and r.ok:
            self.session_open = True
            hello = getattr(self.driver, "hello", None)
            self.link_message = "connected" if hello is None else (
                f"connected: protocol {hello.version}, firmware {hello.fw_major}.{hello.fw_minor}, "
                f"control {hello.control_rate_hz} Hz"
            )
            if hello is not None:
                entry["mcu"] = self.link_message[len("connected: "):]
            self.last_telemetry_s = self.time_s
        if button == UPLOAD and r.ok:
            self.uploaded, self.uploaded_points = self._to_upload
            entry.update(points=len(self.uploaded_points), spacing_m=self.uploaded.spacing_m,
                         duration_s=float(self.uploaded_points[-1, 0]))
        if button == START:
            self.start_pending = False
            fresh = self.swing is None or self.swing.outcome is not None
            if r.ok and fresh and self.uploaded is not None and self.mode != p.Mode.SWING:
                self._new_swing()  # before the first SWING telemetry frame
        if r.error == "LinkTimeoutError":  # no reply after the interface's retries
            self._link_down(f"no reply from the MCU: {r.message}")
        if r.error == "McuResetError":
            self.session_open = False
            self.uploaded = None
            self.link_message = "the MCU was reset: connect and upload again"
        self.log.write("result", self.time_s, **entry)

    def _new_swing(self) -> None:
        self.swing = _Swing(
            points=self.uploaded_points,
            target_bar=np.asarray(self.uploaded.target_bar, float),
            spacing_m=float(self.uploaded.spacing_m),
            controller=self.controller,
            alpha=self.alpha,
        )

    def _on_telemetry(self, t: p.Telemetry) -> None:
        prev = self.telemetry
        self.telemetry = t
        self.last_telemetry_s = self.time_s
        if prev is not None and prev.mode != t.mode:
            self.log.write("mode", self.time_s, **{"from": p.Mode(prev.mode).name, "to": p.Mode(t.mode).name})
        if (prev.fault_flags if prev is not None else 0) != t.fault_flags:
            self.log.write("faults", self.time_s, faults=[f.name for f in t.faults])
        if self.session_open and not t.flags & p.TelemetryFlag.SESSION:
            self.session_open = False
            self.uploaded = None
            self.link_message = "the MCU has no session (it was reset): connect and upload again"
            self.log.write("link", self.time_s, state="down", message=self.link_message)
        if t.mode == p.Mode.SWING:
            if self.swing is None or self.swing.outcome is not None:
                if self.uploaded is None:
                    return
                self._new_swing()
            self.swing.t.append(t.swing_time_s)
            self.swing.q.append(t.q)
            self.swing.v.append(t.v)
        elif prev is not None and prev.mode == p.Mode.SWING and self.swing is not None:
            self._finish_swing(t)

    def _finish_swing(self, t: p.Telemetry) -> None:
        """The swing's outcome from the first frame after it: the hand (closed-form FK of the telemetry's
        joint angles) within the capture radius of the target bar, the swing having run to T."""
        s = self.swing
        T = float(s.points[-1, 0])
        end_time = max(t.swing_time_s, s.t[-1] if s.t else 0.0)
        completed = end_time >= T - 0.03
        err = float(np.linalg.norm(hand_position(self.params, t.q) - s.target_bar))
        caught = bool(completed and err <= self.params.capture_radius_m)
        s.outcome = {
            "caught": caught,
            "completed": bool(completed),
            "hand_error_m": round(err, 5),
            "capture_radius_m": self.params.capture_radius_m,
            "swing_time_s": round(float(end_time), 4),
            "duration_s": round(T, 4),
            "spacing_m": s.spacing_m,
            "controller": s.controller,
            "alpha": s.alpha,
            "mode_after": p.Mode(t.mode).name,
            "faults": [f.name for f in t.faults],
        }
        extra = getattr(self.driver, "swing_truth", None)
        if callable(extra):
            s.outcome.update(extra())
        self.log.write("swing", self.time_s, **s.outcome)

    # -- the page --------------------------------------------------------------------------------
    def desired_configuration(self) -> np.ndarray | None:
        """q_d the MCU tracks now (the ghost): the point at the swing time during a swing, the first point
        when homing or ready, the last one when holding after a swing; None without a trajectory."""
        pts, t = self.uploaded_points, self.telemetry
        if pts is None or t is None or not self._trajectory_on_mcu():
            return None
        if t.mode == p.Mode.SWING:
            return np.array([np.interp(t.swing_time_s, pts[:, 0], pts[:, 1 + j]) for j in range(3)])
        if t.mode == p.Mode.HOLD and self.swing is not None and self.swing.outcome is not None:
            return pts[-1, 1:4].astype(float)
        return pts[0, 1:4].astype(float)

    def banner(self) -> str | None:
        if not self.driver.is_open or not self.session_open:
            return f"LINK DOWN: {self.link_message}. Buttons are disabled until Connect succeeds."
        if not self.link_ok:
            return f"LINK SILENT: {self.link_message}"
        if self.mode == p.Mode.FAULT:
            return "FAULT: " + ", ".join(f.name for f in self.telemetry.faults) + " (Clear fault to leave)"
        return None

    def view(self) -> dict:
        """Everything the page shows, as JSON-ready values."""
        t = self.telemetry
        view = {
            "time_s": round(self.time_s, 3),
            "link": "up" if self.link_ok else "down",
            "link_message": self.link_message,
            "banner": self.banner(),
            "mode": None if t is None else p.Mode(t.mode).name,
            "faults": [] if t is None else [f.name for f in t.faults],
            "grippers": [] if t is None else [g.name for g in t.gripper_states],
            "motors_on": None if t is None else bool(t.flags & p.TelemetryFlag.MOTORS),
            "q": None if t is None else [round(float(x), 4) for x in t.q],
            "enabled": [b for b in BUTTONS if b in self.enabled()],
            "selected": {"spacing_m": self.spacing_m, "alpha": self.alpha, "controller": self.controller},
            "planning": self.upload_waiting is not None,
            "uploaded": None
            if self.uploaded is None
            else {"spacing_m": self.uploaded.spacing_m, "duration_s": float(self.uploaded_points[-1, 0])},
            "swing": None,
            "log": self.log.tail(14),
        }
        s = self.swing
        if s is not None:
            step = max(1, len(s.points) // _PLOT_POINTS)
            d = s.points[::step]
            view["swing"] = {
                "t_d": np.round(d[:, 0], 4).tolist(),
                "q_d": np.round(d[:, 1:4], 4).tolist(),
                "v_d": np.round(d[:, 4:7], 4).tolist(),
                "t": np.round(np.array(s.t), 4).tolist(),
                "q": np.round(np.array(s.q), 4).tolist(),
                "v": np.round(np.array(s.v), 4).tolist(),
                "outcome": s.outcome,
            }
        return view

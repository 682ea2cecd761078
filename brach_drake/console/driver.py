"""The robot behind the console, driven without blocking: a :class:`~.HardwareSession` whose
requests are submitted and whose results are read on the next poll.

* :class:`SerialDriver`: the MCU on a serial port (``/dev/rfcomm0``); the simulator that holds the
  :class:`~brach_drake.hardware.interface.HardwareInterface` runs at real time.
* :class:`SilDriver`: the host-built firmware in lockstep with the Drake swing plant (software in the loop,
  :func:`~brach_drake.hardware.bridge.add_firmware_in_the_loop`), with a :class:`SilRig` standing in for
  the ladder and the operator: the bars hold the robot while both hands are closed, the swing hand catches
  the target bar if it closes within the capture radius, and ``Move to initial`` carries the robot back to
  the plan's first configuration while the firmware homes its shoulders.

Both close the link when it fails (a serial port error, a firmware that stopped answering) and report the
error on the next ``poll()``; ``open`` builds everything anew (the console's ``Connect``).
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from ..hardware import protocol as p
from ..hardware.interface import Connect, HardwareInterface, Send, Upload
from ..hardware.session import HardwareSession
from ..kinematics import hand_position
from ..params import PAPER_ROBOT, RobotParams
from .logic import DriverUpdate

DEFAULT_TELEMETRY_PERIOD_MS = 10
DEFAULT_LINK_TIMEOUT_MS = 500


class SessionDriver:
    """Common part: the session, its requests and its polling. Subclasses implement ``_build()``
    returning ``(simulator, hardware_interface, on_step)`` and may override ``_release()``. ``params``:
    the robot the MCU is told it drives (HELLO) and the plans are for (upload)."""

    def __init__(self, params: RobotParams = PAPER_ROBOT, realtime_rate: float = 1.0, step_s: float = 0.01):
        self.params = params
        self.robot_model = p.robot_model(params)
        self.realtime_rate = realtime_rate
        self.step_s = step_s
        self.session: HardwareSession | None = None
        self._error: str | None = None
        self._last_time_s = 0.0
        self._offset_s = 0.0
        self._results_seen: set[int] = set()
        self.hello: p.HelloReply | None = None

    @property
    def is_open(self) -> bool:
        return self.session is not None

    def _build(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def _release(self) -> None:
        """Close what :meth:`_build` opened."""

    def open(self) -> None:
        self.close()
        sim, hw, on_step = self._build()
        sim.set_target_realtime_rate(self.realtime_rate)
        self._offset_s = self._last_time_s  # a reopened link's clock continues the session's
        self.session = HardwareSession(sim, hw, on_step=on_step)
        self._results_seen.clear()
        self._error = None

    def close(self) -> None:
        if self.session is not None:
            self.session = None
            self._release()

    def _submit(self, request) -> int:
        if self.session is None:
            raise p.LinkLostError("the link is closed: press Connect")
        return self.session.submit(request)

    def connect(self) -> int:
        cfg = p.Config(DEFAULT_TELEMETRY_PERIOD_MS, DEFAULT_LINK_TIMEOUT_MS)
        return self._submit(Connect(config=cfg, robot=self.robot_model))

    def upload(self, points: np.ndarray, plan) -> int:
        return self._submit(Upload(points, robot=self.robot_model))

    def move_to_initial(self, duration_s: float, swing_hand: int) -> int:
        return self._submit(Send(p.MoveToInitial(duration_s, int(swing_hand))))

    def start_swing(self, alpha: float) -> int:
        return self._submit(Send(p.StartSwing(float(alpha), 0.0)))

    def stop(self) -> int:
        return self._submit(Send(p.Stop(0)))

    def gripper(self, hand: int, close: bool) -> int:
        return self._submit(Send(p.Gripper(int(hand), int(close))))

    def clear_fault(self) -> int:
        return self._submit(Send(p.ClearFault()))

    def advance(self, dt_s: float | None = None) -> None:
        """Run the session for ``dt_s`` (default ``step_s``); a failing link closes the driver."""
        if self.session is None:
            return
        try:
            self.session.step(self.step_s if dt_s is None else dt_s)
        except p.ProtocolError as e:
            self._error = f"{type(e).__name__}: {e}"
            self.close()

    def poll(self) -> DriverUpdate:
        if self.session is None:
            err, self._error = self._error, None
            return DriverUpdate(time_s=self._last_time_s, error=err)
        s = self.session
        self._last_time_s = self._offset_s + s.time
        status = s.status
        frames = tuple(s.log)
        s.clear_log()
        results = tuple(r for r in status.results if r.serial not in self._results_seen)
        self._results_seen.update(r.serial for r in results)
        if status.hello is not None:
            self.hello = status.hello
        return DriverUpdate(time_s=self._last_time_s, telemetry=frames, results=results)


class SerialDriver(SessionDriver):
    """The MCU on ``port`` at ``baudrate``, the interface's simulator at real time. ``open_port``: a
    function returning an open pyserial-compatible port to use instead of opening ``port`` (tests)."""

    def __init__(self, port: str, baudrate: int = 115200, params: RobotParams = PAPER_ROBOT,
                 step_s: float = 0.01, open_port=None):
        super().__init__(params, realtime_rate=1.0, step_s=step_s)
        self.port, self.baudrate = port, baudrate
        self._open_port = open_port
        self._link = None

    def _build(self):
        from ..hardware.link import SerialLink

        port = self._open_port() if self._open_port is not None else None
        self._link = SerialLink(self.port, self.baudrate, serial_port=port)
        builder = DiagramBuilder()
        hw = builder.AddSystem(HardwareInterface(self._link))
        sim = Simulator(builder.Build())
        sim.Initialize()
        return sim, hw, None

    def _release(self) -> None:
        if self._link is not None:
            self._link.close()
            self._link = None


def _smoothstep_hermite(s: float) -> tuple[float, float]:
    """h(s) = 3 s^2 - 2 s^3 and dh/ds on [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return 3 * s * s - 2 * s**3, 6 * s - 6 * s * s


class SilRig:
    """The ladder and the operator's hands in software in the loop (a HardwareSession ``on_step`` hook).

    The swing model pins the left hand (the holding hand); the right hand swings. While both grippers are
    closed the bars hold the robot still. When the right gripper opens the plant moves freely; when it
    closes again within the capture radius of the target bar the robot is caught and held there, otherwise
    it swings on from the left hand. ``carry_to()`` moves the held robot along a smooth path to a new
    configuration (q and v consistent, so the simulated IMU feels only the path's own accelerations).
    """

    def __init__(self, plant, plant_context, bridge, bridge_context, params: RobotParams, q0: np.ndarray):
        self.plant, self.pc = plant, plant_context
        self.bridge, self.bc = bridge, bridge_context
        self.params = params
        self.x_hold = np.concatenate([q0, np.zeros(3)])
        self.free = False
        self.target_bar = np.array([np.inf, np.inf])
        self.caught: bool | None = None
        self.catch_hand_error_m: float | None = None
        self._carry = None

    def carry_to(self, q: np.ndarray, start_s: float, duration_s: float) -> None:
        x = self.plant.GetPositionsAndVelocities(self.pc)
        self._carry = (x[:3].copy(), np.asarray(q, float).copy(), start_s, duration_s)
        self.free = False

    def __call__(self, session) -> None:
        right_closed = self.bridge.GetOutputPort("gripper_close").Eval(self.bc)[p.Hand.RIGHT] > 0.5
        if self._carry is not None:
            qa, qb, t0, d = self._carry
            h, dh = _smoothstep_hermite((session.time - t0) / d)
            self.x_hold = np.concatenate([qa + h * (qb - qa), dh / d * (qb - qa)])
            if session.time >= t0 + d:
                self.x_hold[3:] = 0.0
                self._carry = None
        elif not self.free and not right_closed:
            self.free = True  # opened in the step just simulated: the plant moved freely in it
            self.caught = self.catch_hand_error_m = None
        elif self.free and right_closed:
            q = self.plant.GetPositions(self.pc)
            err = float(np.linalg.norm(hand_position(self.params, q) - self.target_bar))
            self.catch_hand_error_m = err
            self.caught = err <= self.params.capture_radius_m
            if self.caught:  # both bars hold the robot from now on
                self.free = False
                self.x_hold = np.concatenate([q, np.zeros(3)])
        if not self.free:
            self.plant.SetPositionsAndVelocities(self.pc, self.x_hold)


class SilDriver(SessionDriver):
    """The host-built firmware and the Drake swing plant behind the console (see the module docstring).

    Args:
        params: the robot.
        q0: where the robot hangs at start (the first plan's initial configuration).
        executable: the SIL firmware (default: built on demand by ``make -C embedded sil``).
        realtime_rate: simulated seconds per wall-clock second at most, step by step (0: as fast as the
            machine goes).
    """

    def __init__(
        self,
        params: RobotParams = PAPER_ROBOT,
        q0: np.ndarray | None = None,
        executable=None,
        realtime_rate: float = 1.0,
        step_s: float = 0.01,
    ):
        super().__init__(params, realtime_rate=0.0, step_s=step_s)
        self.pace_rate = realtime_rate
        self.q0 = np.zeros(3) if q0 is None else np.asarray(q0, float)
        self.executable = executable
        self.sil = None
        self.rig: SilRig | None = None
        self.bridge = None

    def _build(self):
        from ..hardware.bridge import SilFirmware, add_firmware_in_the_loop
        from ..model import build_swing_diagram

        q_start = self.q0 if self.rig is None else self.rig.x_hold[:3]
        self.sil = SilFirmware(self.executable)
        try:
            builder = DiagramBuilder()
            plant_diagram, plant, _ = build_swing_diagram(self.params)
            plant_sys = builder.AddSystem(plant_diagram)
            # 1 kHz: the rig holds the plant at every firmware tick (see notebooks/06_hardware.ipynb)
            bridge, hw = add_firmware_in_the_loop(
                builder, plant_sys.GetOutputPort("state"), plant_sys.GetInputPort("u"), self.sil,
                self.params, interface_period_s=1e-3,
            )
            sim = Simulator(builder.Build())
            root = sim.get_mutable_context()
            pc = plant.GetMyMutableContextFromRoot(root)
            plant.SetPositionsAndVelocities(pc, np.concatenate([q_start, np.zeros(3)]))
            sim.Initialize()
        except Exception:
            self.sil.close()
            raise
        self.bridge = bridge
        self.rig = SilRig(plant, pc, bridge, bridge.GetMyContextFromRoot(root), self.params, q_start)
        return sim, hw, self.rig

    def _release(self) -> None:
        if self.sil is not None:
            self.sil.close()
            self.sil = None

    def advance(self, dt_s: float | None = None) -> None:
        """Like :meth:`SessionDriver.advance`, paced step by step: a step takes at least ``dt_s /
        realtime_rate`` of wall-clock time, and a simulation that fell behind does not race to catch up
        (Drake's own pacing would, and a swing would flash past on the page)."""
        dt = self.step_s if dt_s is None else dt_s
        start = time.monotonic()
        super().advance(dt)
        if self.pace_rate > 0:
            time.sleep(max(0.0, start + dt / self.pace_rate - time.monotonic()))

    def drop_link(self, dropped: bool = True) -> None:
        """Simulate a Bluetooth disconnect (bytes lost both ways) or its end."""
        if self.sil is not None:
            self.sil.link.connected = not dropped

    def upload(self, points: np.ndarray, plan) -> int:
        serial = super().upload(points, plan)
        self._plan = plan
        return serial

    def move_to_initial(self, duration_s: float, swing_hand: int) -> int:
        if swing_hand != p.Hand.RIGHT:
            raise ValueError("software in the loop swings the right hand (the swing model pins the left)")
        serial = super().move_to_initial(duration_s, swing_hand)
        plan = getattr(self, "_plan", None)
        if plan is not None and self.rig is not None:
            self.rig.target_bar = np.asarray(plan.target_bar, float)
            self.rig.carry_to(plan.x[0, :3], self.session.time, duration_s)
        return serial

    def swing_truth(self) -> dict:
        """The plant's view of the last catch (the console logs it beside its telemetry-based verdict)."""
        if self.rig is None or self.rig.catch_hand_error_m is None:
            return {}
        return {"sil_plant_caught": bool(self.rig.caught),
                "sil_plant_hand_error_m": round(self.rig.catch_hand_error_m, 5)}

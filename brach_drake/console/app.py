"""One console session: the planner, the robot driver, the logic, the session log and the servers, built
together and closed together (``diagrams/console.py`` and the hardware notebook use it).

    app = ConsoleApp.sil(Path("out/console"))       # or ConsoleApp.serial("/dev/rfcomm0", out_dir)
    print(app.url)
    app.run()                                       # until Ctrl-C / SIGTERM / app.stop()
    app.close()

The loop runs in the caller's thread (Meshcat lives in a process of its own, the console's server in a
thread of its own); a notebook that wants its kernel back runs ``diagrams/console.py --sil`` as a
subprocess, or :meth:`ConsoleApp.run` in a thread.
"""

from __future__ import annotations

import concurrent.futures
import json
import os
from pathlib import Path

from ..hardware.protocol import Hand
from ..params import PAPER_ROBOT, RobotParams
from ..planning import SwingPlan, plan_swing
from .driver import SerialDriver, SessionDriver, SilDriver
from .logic import OperatorConsole, SessionLog
from .web import ConsoleServer


def _read_log(path: Path) -> list[dict]:
    """This session's lines of a session log (a log appended to by earlier sessions starts after the last
    ``start`` line)."""
    lines = [json.loads(x) for x in Path(path).read_text().splitlines() if x.strip()]
    starts = [i for i, e in enumerate(lines) if e.get("event") == "start"]
    return lines[starts[-1]:] if starts else lines


def make_planner(params: RobotParams, saved: SwingPlan | None = None):
    """``planner(spacing_m) -> SwingPlan``: ``saved`` for its own spacing, else iLQR with the motors' torque
    limit; a plan that misses the bar raises ValueError."""

    def planner(spacing_m: float) -> SwingPlan:
        if saved is not None and abs(saved.spacing_m - spacing_m) < 1e-9:
            return saved
        plan = plan_swing(params, spacing_m, torque_limit_nm=params.motor.continuous_torque_nm)
        if not plan.reaches_bar:
            raise ValueError(f"the {spacing_m} m plan misses the bar ({plan.reason})")
        return plan

    return planner


class ConsoleApp:
    """See the module docstring. Build with :meth:`sil` or :meth:`serial`."""

    def __init__(
        self,
        driver: SessionDriver,
        out_dir: str | os.PathLike,
        first_plan: SwingPlan,
        planner,
        params: RobotParams = PAPER_ROBOT,
        alpha: float = 0.0,
        swing_hand: int = Hand.RIGHT,
        host: str = "127.0.0.1",
        http_port: int = 7080,
        robot: str = "",
        token: str | None = None,
        view: bool = True,
    ):
        self.driver = driver
        self.log = SessionLog(Path(out_dir) / "session.jsonl")
        self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=1)
        spacing = float(first_plan.spacing_m)
        try:
            self.console = OperatorConsole(
                driver, self.log, planner, self._executor, params, spacing_m=spacing, alpha=alpha,
                swing_hand=swing_hand, known_plans={spacing: first_plan},
            )
            self.log.write("start", 0.0, robot=robot, spacing_m=spacing)
            self.server = ConsoleServer(self.console, params, host=host, http_port=http_port, token=token,
                                        view=view)
        except BaseException:
            self._executor.shutdown(wait=False)
            self.log.close()
            raise

    @classmethod
    def sil(cls, out_dir, spacing_m: float = 0.4, plan: SwingPlan | None = None, realtime_rate: float = 1.0,
            params: RobotParams = PAPER_ROBOT, **kwargs) -> ConsoleApp:
        """Software in the loop: the host-built firmware and the Drake plant, the robot hanging at the first
        plan's initial configuration."""
        planner = make_planner(params, plan)
        first = plan if plan is not None else planner(spacing_m)
        driver = SilDriver(params, q0=first.x[0, :3], realtime_rate=realtime_rate)
        return cls(driver, out_dir, first, planner, params, robot="sil", **kwargs)

    @classmethod
    def serial(cls, port: str, out_dir, baudrate: int = 115200, spacing_m: float = 0.4,
               plan: SwingPlan | None = None, params: RobotParams = PAPER_ROBOT, **kwargs) -> ConsoleApp:
        """The MCU on a serial port (opened at the first Connect)."""
        planner = make_planner(params, plan)
        first = plan if plan is not None else planner(spacing_m)
        return cls(SerialDriver(port, baudrate, params), out_dir, first, planner, params,
                   robot=f"{port} at {baudrate} baud", **kwargs)

    @property
    def url(self) -> str:
        """The page to open, with the session's token (only its holder drives the robot)."""
        return self.server.url

    def run(self, max_wall_s: float | None = None) -> None:
        """The console loop, until ``stop()`` (or ``max_wall_s`` of wall-clock time)."""
        self.server.run(self.driver.advance, max_wall_s)

    def summary(self) -> dict:
        """The session in numbers: swings started and their outcomes, refusals, NACKs, link drops."""
        events = [e for e in _read_log(self.log.path) if e.get("time_s") is not None]
        swings = [e for e in events if e["event"] == "swing"]
        return {
            "swings": len(swings),
            "caught": sum(1 for e in swings if e["caught"]),
            "missed": sum(1 for e in swings if not e["caught"]),
            "presses": sum(1 for e in events if e["event"] == "press"),
            "refused": sum(1 for e in events if e["event"] == "refused"),
            "nacks": sum(1 for e in events if e["event"] == "result" and e.get("reply") == "NACK"),
            "link_drops": sum(1 for e in events if e["event"] == "link" and e["state"] == "down"),
            "log": str(self.log.path),
        }

    def stop(self) -> None:
        self.server.stop_event.set()

    def close(self) -> None:
        """Stop the loop, the servers and the robot link (the SIL firmware process ends), close the log."""
        self.stop()
        self.server.close()
        self.driver.close()
        self._executor.shutdown(wait=False, cancel_futures=True)
        if not self.log.closed:
            self.log.write("end", self.console.time_s)
            self.log.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

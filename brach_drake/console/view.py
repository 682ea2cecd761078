"""The console's 3D view: Drake's Meshcat in a process of its own, drawing the robot, its ghost and the bars.

Meshcat is the view only: it registers no button and no slider, so nothing that reaches its websocket can
act on the robot. It listens on 127.0.0.1 alone and the browser reaches it through the console's server
(:mod:`~brach_drake.console.web`), which checks Host, Origin and the session's token and passes nothing from
the browser on. A frame sent to Meshcat's own port directly (a local page can guess it) can end Meshcat's
server, and Drake then aborts the process it runs in; that process is this child, not the console:
:class:`MeshcatView` notices, the console says so and goes on, its commands and ``Stop`` unaffected.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatParams, Rgba
from pydrake.math import RigidTransform, RotationMatrix

from ..kinematics import shoulder_position, unit
from ..params import RobotParams

VIEW_HOST = "127.0.0.1"
"""Meshcat's interface, whatever ``--host`` the console listens on: only the console's proxy connects."""
ROBOT_RGBA = {"arm1": (0.15, 0.35, 0.9, 1.0), "body": (0.3, 0.3, 0.3, 1.0), "arm2": (0.95, 0.5, 0.1, 1.0)}
GHOST_ALPHA = 0.3
LINK_WIDTH_M = 0.03


def link_frames(params: RobotParams, q) -> dict[str, tuple[np.ndarray, float, float]]:
    """Each link's (centre (x, z) m, direction angle phi of u(phi) along it, length m) at ``q``."""
    L, Lb = params.arm_length_m, params.body_length_m
    s = shoulder_position(params, q)
    phi1, beta, phi3 = q[0], q[0] + q[1], q[0] + q[1] + q[2] + np.pi
    return {
        "arm1": (0.5 * s, phi1, L),
        "body": (s + 0.5 * Lb * unit(beta), beta, Lb),
        "arm2": (s + 0.5 * L * unit(phi3), phi3, L),
    }


class ConsoleScene:
    """The robot, its ghost and the bars in Meshcat (paths under ``/console``)."""

    def __init__(self, meshcat, params: RobotParams):
        self.meshcat, self.params = meshcat, params
        for name, (_, _, length) in link_frames(params, np.zeros(3)).items():
            box = Box(LINK_WIDTH_M, LINK_WIDTH_M, length)
            r, g, b, a = ROBOT_RGBA[name]
            meshcat.SetObject(f"/console/robot/{name}", box, Rgba(r, g, b, a))
            meshcat.SetObject(f"/console/ghost/{name}", box, Rgba(r, g, b, GHOST_ALPHA))
        self._shown = {"robot": None, "ghost": None}
        self._bars: tuple | None = None
        for which in self._shown:
            meshcat.SetProperty(f"/console/{which}", "visible", False)
        # the bars and the hanging robot left of Meshcat's panel
        meshcat.Set2dRenderMode(xmin=-1.0, xmax=1.0, ymin=-0.825, ymax=0.825)
        meshcat.SetCameraPose([0.45, -1.0, -0.375], [0.45, 0.0, -0.375])

    def set_bars(self, spacing_m: float) -> None:
        bars = (-spacing_m, 0.0, spacing_m)
        if bars == self._bars:
            return
        self._bars = bars
        r = self.params.bar_radius_m
        for i, x in enumerate(bars):
            path = f"/console/bars/{i}"
            self.meshcat.SetObject(path, Cylinder(r, 0.2), Rgba(0.55, 0.55, 0.6, 1.0))
            X = RigidTransform(RotationMatrix.MakeXRotation(np.pi / 2), [x, 0.0, 0.0])
            self.meshcat.SetTransform(path, X)

    def draw(self, which: str, q) -> None:
        """Pose ``which`` ("robot" or "ghost") at ``q`` (hidden for None)."""
        if q is None:
            if self._shown[which] is not None:
                self.meshcat.SetProperty(f"/console/{which}", "visible", False)
                self._shown[which] = None
            return
        q = tuple(round(float(x), 5) for x in q)
        if q == self._shown[which]:
            return
        if self._shown[which] is None:
            self.meshcat.SetProperty(f"/console/{which}", "visible", True)
        self._shown[which] = q
        y = 0.02 if which == "ghost" else 0.0  # the ghost a little behind the robot (the camera is at -y)
        for name, (c, phi, _) in link_frames(self.params, np.array(q)).items():
            # the box's axis is z; R_y(-phi) turns -z into u(phi) = (sin phi, -cos phi) in x-z
            X = RigidTransform(RotationMatrix.MakeYRotation(-phi), [c[0], y, c[1]])
            self.meshcat.SetTransform(f"/console/{which}/{name}", X)


def _serve(rx: Connection, tx: Connection) -> None:
    """The child: Meshcat and the scene, drawing what the console sends until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C ends the console, which then closes the pipe
    params = rx.recv()
    meshcat = Meshcat(MeshcatParams(host=VIEW_HOST))
    scene = ConsoleScene(meshcat, params)
    tx.send(("port", meshcat.port()))
    while True:
        try:
            kind, *args = rx.recv()
        except (EOFError, OSError):
            return
        if kind == "bars":
            scene.set_bars(*args)
        elif kind == "draw":
            scene.draw(*args)


class MeshcatView:
    """The parent's handle on the view process (``python -m brach_drake.console.view``):
    ``draw()`` and ``set_bars()`` send,
    never block on a dead child, and record why it died (:attr:`down`)."""

    def __init__(self, params: RobotParams):
        to_child, from_parent = os.pipe()
        from_child, to_parent = os.pipe()
        root = str(Path(__file__).resolve().parents[2])
        path = os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))
        env = {**os.environ, "PYTHONPATH": path}
        self.process = subprocess.Popen(
            [sys.executable, "-m", "brach_drake.console.view", str(to_child), str(to_parent)],
            pass_fds=(to_child, to_parent), env=env, stdin=subprocess.DEVNULL,
        )
        os.close(to_child)
        os.close(to_parent)
        self._tx = Connection(from_parent, readable=False)
        self._rx = Connection(from_child, writable=False)
        self.port: int | None = None
        """Meshcat's port on 127.0.0.1, once the child has started it"""
        self.down: str | None = None
        """why the view stopped (None while it runs)"""
        self._sent: dict = {}
        self._send("params", params)

    def _lost(self, why: str) -> None:
        if self.down is None:
            self.down = f"the 3D view's Meshcat process ended ({why}, exit code {self.process.poll()})"

    def alive(self) -> bool:
        """Poll the child: its port once it is known, its death once it happened."""
        if self.down is not None:
            return False
        if self.process.poll() is not None:
            self._lost("it exited")
            return False
        if self.port is None:
            try:
                if self._rx.poll():
                    kind, port = self._rx.recv()
                    self.port = int(port) if kind == "port" else None
            except (EOFError, OSError):
                self._lost("its pipe closed")
                return False
        return True

    def _send(self, key, msg) -> None:
        if self._sent.get(key) == msg or not self.alive():
            return
        try:
            self._tx.send(msg)
            self._sent[key] = msg
        except (OSError, EOFError):
            self._lost("its pipe broke")

    def set_bars(self, spacing_m: float) -> None:
        self._send("bars", ("bars", float(spacing_m)))

    def draw(self, which: str, q) -> None:
        self._send(which, ("draw", which, None if q is None else tuple(round(float(x), 5) for x in q)))

    def close(self) -> None:
        self._tx.close()
        self._rx.close()
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=5)


if __name__ == "__main__":
    _serve(Connection(int(sys.argv[1]), writable=False), Connection(int(sys.argv[2]), readable=False))

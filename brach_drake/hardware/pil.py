"""Processor in the loop: the firmware cross-compiled for a Cortex-M4F, run by QEMU, in lockstep with a plant.

:class:`PilFirmware` builds ``embedded/build/pil/brach_fw_pil.elf`` (``make -C embedded pil``: the unchanged
firmware core and main loop, the PIL board's HAL, start-up code and linker script) and starts
``qemu-system-arm -M mps2-an386`` (an ARM MPS2 FPGA board with a Cortex-M4 and FPU; QEMU's STM32F405 boards
model only 128 KB of SRAM, less than the firmware's 2000-point trajectory buffer needs) with:

* UART0 on a pseudo-terminal: the host link, opened by a :class:`~brach_drake.hardware.link.SerialLink`
  for a :class:`~brach_drake.hardware.interface.HardwareInterface`, as the robot's Bluetooth port would be;
* UART1 on a Unix socket: the sensor and actuator packets of the SIL lockstep (``embedded/PROTOCOL.md``),
  the PIL actuator packet carrying three measurements more.

It is a drop-in for :class:`~brach_drake.hardware.bridge.SilFirmware` in a
:class:`~brach_drake.hardware.bridge.FirmwareBridge`. QEMU runs with ``-icount shift=6``: its virtual clock
advances 64 ns per guest instruction, so the SysTick counts the HAL reports measure instructions; a loop of
known length timed at boot (``calib_counts``) converts them (:attr:`PilFirmware.counts_per_instruction`).
"""

from __future__ import annotations

import fcntl
import os
import re
import select
import shutil
import socket
import struct
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bridge import LockstepFirmware, embedded_dir
from .link import SerialLink
from .protocol import LinkTimeoutError

QEMU = "qemu-system-arm"
QEMU_MACHINE = "mps2-an386"
ICOUNT_SHIFT = 6
"""QEMU ``-icount shift``: 2**6 ns of virtual time per guest instruction."""
SYSCLK_HZ = 25_000_000
"""The AN386's system clock, which SysTick counts."""
CALIB_INSTRUCTIONS = 2 * 50_000 + 1
"""Instructions between the two SysTick reads of the HAL's boot calibration loop (embedded/pil/hal_pil.c)."""
PIL_BAUD = 115200
PIL_ACT_FMT = "<3I2f4B4I"
STACK_RESERVED_BYTES = 8192
"""The stack the PIL linker script reserves (and the STM32F427's, target/stm32f427.ld)."""
PIL_STEP_TIMEOUT_S = 30.0
"""Longest wall-clock wait for one emulated tick: QEMU hands each received byte from its I/O thread to the
CPU's, so a tick that receives a 250-byte trajectory chunk takes 0.1-1 s on a loaded machine."""
DEFAULT_CPI = 1.5
"""Cycles per instruction assumed for the Cortex-M4F load estimate (docs/hardware.md, "PIL")."""


def build_pil_firmware() -> Path:
    """``make -C embedded pil`` (incremental); returns the ELF. Raises RuntimeError with make's output.
    Concurrent callers (parallel test workers) take turns on a lock file, as for the SIL build."""
    emb = embedded_dir()
    if shutil.which("arm-none-eabi-gcc") is None:
        raise RuntimeError(
            "arm-none-eabi-gcc is missing: `make -C embedded toolchain` installs it (root or sudo)"
        )
    (emb / "build").mkdir(exist_ok=True)
    with open(emb / "build" / ".pil-build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        cmd = ["make", "-C", str(emb), "--no-print-directory", "pil"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(f"building the PIL firmware failed:\n{r.stdout}\n{r.stderr}")
    return emb / "build" / "pil" / "brach_fw_pil.elf"


@dataclass(frozen=True)
class PilMeasurements:
    """What the emulated MCU measured over the ticks run so far."""

    tick_instructions: np.ndarray
    """per tick: guest instructions from the sensor packet's arrival to the actuator packet (main.c's work)"""
    background_instructions: np.ndarray
    """per tick: guest instructions of the background loop after it (the onboard MPC's slice)"""
    stack_high_water_bytes: int
    counts_per_instruction: float

    def cpu_load_percent(self, clock_hz: float = 180e6, cpi: float = DEFAULT_CPI) -> float:
        """The largest tick's share (%) of the 1 ms period at ``clock_hz`` with ``cpi`` cycles/instruction."""
        return float(100.0 * self.tick_instructions.max() * cpi / clock_hz / 1e-3)

    def loop_load_percent(self, clock_hz: float = 180e6, cpi: float = DEFAULT_CPI) -> float:
        """The largest main-loop iteration's share (%) of 1 ms: a tick and the background slice after it."""
        both = self.tick_instructions[:-1] + self.background_instructions[1:]
        return float(100.0 * both.max() * cpi / clock_hz / 1e-3) if both.size else 0.0

    def solves(self, idle_instructions: float = 1000.0, ticks: int | None = None) -> list[tuple[int, float]]:
        """The background's solves: runs of consecutive ticks whose background did more than
        ``idle_instructions``, as (slices, instructions), over the first ``ticks`` ticks (default all: past
        the start of the catch's predictions, which run back to back, the runs are no longer solves)."""
        out, run, total = [], 0, 0.0
        for b in self.background_instructions[:ticks]:
            if b > idle_instructions:
                run, total = run + 1, total + b
            elif run:
                out.append((run, total))
                run, total = 0, 0.0
        return out


class PilFirmware(LockstepFirmware):
    """The PIL firmware in QEMU, its lockstep socket and its link pty. Use as a context manager.

    Args:
        elf: the PIL image (default: build it).
        baudrate: must be 115200 (the PIL HAL's fixed simulated rate).
        step_timeout_s: longest wall-clock wait for one tick's actuator packet; QEMU is then stopped and
            ``step()`` raises LinkTimeoutError.
    """

    def __init__(
        self,
        elf: str | os.PathLike | None = None,
        baudrate: int = PIL_BAUD,
        step_timeout_s: float = PIL_STEP_TIMEOUT_S,
    ):
        if baudrate != PIL_BAUD:
            raise ValueError(f"PilFirmware(baudrate={baudrate!r}): the PIL HAL runs its link at {PIL_BAUD}")
        if not step_timeout_s > 0:
            raise ValueError(f"PilFirmware(step_timeout_s={step_timeout_s!r}): must be > 0 s")
        qemu = shutil.which(QEMU)
        if qemu is None:
            raise RuntimeError(f"{QEMU} is missing: `make -C embedded qemu` installs it (root or sudo)")
        self.elf = str(elf or build_pil_firmware())
        self.step_timeout_s = float(step_timeout_s)
        self.baudrate = baudrate
        self.tick = 0
        self._reset_next = False
        self._act_size = struct.calcsize(PIL_ACT_FMT)
        self._counts: list[int] = []
        self._background: list[int] = []
        self._stack_hw = 0
        self._calib = 0
        self._dir = tempfile.mkdtemp(prefix="bd-pil-")
        sock_path = os.path.join(self._dir, "io.sock")
        server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        server.bind(sock_path)
        server.listen(1)
        self._stderr = open(os.path.join(self._dir, "qemu.log"), "w+")
        self.process = subprocess.Popen(
            [
                qemu,
                "-M",
                QEMU_MACHINE,
                "-nodefaults",
                "-display",
                "none",
                "-monitor",
                "none",
                "-chardev",
                "pty,id=link",
                "-chardev",
                f"socket,id=io,path={sock_path}",
                "-serial",
                "chardev:link",
                "-serial",
                "chardev:io",
                "-icount",
                f"shift={ICOUNT_SHIFT}",
                "-kernel",
                self.elf,
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
        )
        try:
            server.settimeout(self.step_timeout_s)
            try:
                self._io, _ = server.accept()
            except OSError as e:
                why = f"{self._name()} did not connect its sensor UART: {self._log()}"
                raise LinkTimeoutError(why) from e
            finally:
                server.close()
            self.pty_name = self._pty_from_stdout()
            self.link = SerialLink(self.pty_name, baudrate)
        except BaseException:
            self._stop()
            raise

    def _pty_from_stdout(self) -> str:
        deadline = time.monotonic() + self.step_timeout_s
        text = b""
        while time.monotonic() < deadline:
            if select.select([self.process.stdout], [], [], 0.1)[0]:
                chunk = os.read(self.process.stdout.fileno(), 4096)
                if not chunk:
                    break
                text += chunk
                m = re.search(rb"redirected to (/dev/pts/\d+) \(label link\)", text)
                if m:
                    return m.group(1).decode()
        raise LinkTimeoutError(f"{self._name()} did not report its link pty: {text!r} {self._log()}")

    def _log(self) -> str:
        self._stderr.flush()
        self._stderr.seek(0)
        return self._stderr.read().strip()[-2000:]

    def _name(self) -> str:
        return f"QEMU {QEMU_MACHINE} running {self.elf} (pid {self.process.pid})"

    def _exchange(self, sensor_packet: bytes) -> bytes:
        try:
            self._io.sendall(sensor_packet)
        except OSError as e:
            raise LinkTimeoutError(f"{self._name()} exited (code {self.process.poll()})") from e
        data = b""
        deadline = time.monotonic() + self.step_timeout_s
        while len(data) < self._act_size:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._io], [], [], left)[0]:
                self._stop()
                raise LinkTimeoutError(
                    f"{self._name()} did not answer tick {self.tick} within {self.step_timeout_s} s; "
                    "it was stopped"
                )
            chunk = self._io.recv(self._act_size - len(data))
            if not chunk:
                raise LinkTimeoutError(f"{self._name()} exited (code {self.process.poll()}): {self._log()}")
            data += chunk
        return data

    def _on_actuators(self, packet: bytes) -> None:
        *_, counts, stack_hw, calib, background = struct.unpack(PIL_ACT_FMT, packet)
        self._counts.append(counts)
        self._background.append(background)
        self._stack_hw = max(self._stack_hw, stack_hw)
        self._calib = calib

    @property
    def counts_per_instruction(self) -> float:
        """SysTick counts per guest instruction, from the boot calibration (1.6 expected: 64 ns x 25 MHz)."""
        if not self._calib:
            raise RuntimeError("PilFirmware: no tick run yet, so no calibration")
        return self._calib / CALIB_INSTRUCTIONS

    def measurements(self, since_tick: int = 0) -> PilMeasurements:
        """Instructions per tick from ``since_tick`` on, the stack high water since boot."""
        cpi = self.counts_per_instruction
        # a tick's packet carries the background of the tick before it: shifted back by one
        background = np.asarray(self._background[since_tick + 1:] + [0], float) / cpi
        return PilMeasurements(
            np.asarray(self._counts[since_tick:], float) / cpi, background, int(self._stack_hw), float(cpi)
        )

    def _stop(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
        self.process.stdout.close()
        self._stderr.close()
        shutil.rmtree(self._dir, ignore_errors=True)

    def close(self) -> None:
        for obj in (getattr(self, "link", None), getattr(self, "_io", None)):
            if obj is not None:
                obj.close()
        self._stop()


def target_memory() -> dict[str, int]:
    """The STM32F427 image's RAM and flash (``make -C embedded size-check``): {ram_bytes, ram_limit_bytes,
    flash_bytes, flash_limit_bytes}. Raises RuntimeError with make's output if it does not build or fit."""
    r = subprocess.run(["make", "-C", str(embedded_dir()), "--no-print-directory", "size-check"],
                       capture_output=True, text=True, timeout=600)
    m = re.search(r"flash (\d+) / (\d+) bytes .* RAM (\d+) / (\d+) bytes", r.stdout)
    if r.returncode != 0 or m is None:
        raise RuntimeError(f"make size-check failed:\n{r.stdout}\n{r.stderr}")
    flash, flash_max, ram, ram_max = map(int, m.groups())
    return {"ram_bytes": ram, "ram_limit_bytes": ram_max, "flash_bytes": flash,
            "flash_limit_bytes": flash_max}

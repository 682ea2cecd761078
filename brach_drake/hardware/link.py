"""Serial link to the MCU over pyserial: a real port (``/dev/rfcomm0``, Bluetooth SPP) or a pseudo-terminal.

The link is the only stateful object of the hardware layer outside a Drake context: it is handed to
:class:`~brach_drake.hardware.interface.HardwareInterface` at construction.

For software in the loop the link keeps byte counts so the lockstep bridge can make every run
reproducible: the bridge tells the firmware how many bytes the host has written (``tx_total``) and tells
the link how many bytes the firmware has written (``expect_rx_total()``); ``read_available()`` then
waits until those bytes have arrived instead of racing the pseudo-terminal.
"""

from __future__ import annotations

import time

import serial

from .protocol import LinkLostError, LinkTimeoutError

DEFAULT_BAUD = 115200
DEFAULT_PORT = "/dev/rfcomm0"


class SerialLink:
    """A byte stream to the MCU.

    Args:
        port: device path (``/dev/rfcomm0``, ``/dev/ttyUSB0``, a pty slave such as ``/dev/pts/3``).
        baudrate: bits per second (default 115200, the Bluetooth SPP module's rate).
        serial_port: an already open pyserial-compatible object to use instead of opening ``port``.
        lockstep_timeout_s: longest wait for bytes announced with ``expect_rx_total()``.
    """

    def __init__(
        self,
        port: str = DEFAULT_PORT,
        baudrate: int = DEFAULT_BAUD,
        serial_port=None,
        lockstep_timeout_s: float = 5.0,
    ):
        if not isinstance(baudrate, int) or baudrate <= 0:
            raise ValueError(f"SerialLink(baudrate={baudrate!r}): must be a positive integer (e.g. 115200)")
        self.port = port
        self.baudrate = baudrate
        try:
            self._ser = (
                serial_port
                if serial_port is not None
                else serial.Serial(port, baudrate=baudrate, timeout=0, write_timeout=2.0)
            )
        except serial.SerialException as e:
            raise LinkTimeoutError(f"cannot open serial port {port!r} at {baudrate} baud: {e}") from e
        self.tx_total = 0
        self.rx_total = 0
        self._rx_expected = None
        self.lockstep_timeout_s = lockstep_timeout_s
        self.connected = True
        """False simulates a dropped link (a Bluetooth disconnect): writes are lost, reads return nothing."""

    # -- lockstep ------------------------------------------------------------------------------
    def expect_rx_total(self, total: int) -> None:
        """The peer has written ``total`` bytes (mod 2**32) in all so far; reads wait for them."""
        self._rx_expected = total

    def _missing(self) -> int:
        if self._rx_expected is None:
            return 0
        return (self._rx_expected - self.rx_total) % (1 << 32)

    # -- I/O -----------------------------------------------------------------------------------
    def _lost(self, what: str, e: Exception) -> LinkLostError:
        return LinkLostError(
            f"serial link to the MCU on {self.port!r} lost while {what}: {e}. The MCU faults to its safe "
            "state on its own after its link timeout; reconnect, then connect (HELLO) again"
        )

    def write(self, data: bytes) -> None:
        if not self.connected:
            return
        try:
            self._ser.write(data)
            self._ser.flush()
        except serial.SerialTimeoutException as e:
            raise LinkTimeoutError(
                f"serial port {self.port!r}: {len(data)} bytes not accepted within the write timeout: {e}"
            ) from e
        except (serial.SerialException, OSError) as e:
            raise self._lost(f"writing {len(data)} bytes", e) from e
        self.tx_total += len(data)

    def read_available(self) -> bytes:
        """Every byte received so far (non-blocking, except for bytes announced by the lockstep bridge).

        Raises ``LinkLostError`` (naming the port) when the port fails, ``LinkTimeoutError`` when
        announced bytes do not arrive within ``lockstep_timeout_s``."""
        try:
            return self._read_available()
        except (serial.SerialException, OSError) as e:
            raise self._lost("reading", e) from e

    def _read_available(self) -> bytes:
        out = bytearray()
        missing = self._missing()
        deadline = time.monotonic() + self.lockstep_timeout_s
        while missing > 0:
            self._ser.timeout = max(0.0, deadline - time.monotonic())
            chunk = self._ser.read(missing)
            if not chunk:
                raise LinkTimeoutError(
                    f"lockstep on {self.port!r}: {missing} announced bytes did not arrive within "
                    f"{self.lockstep_timeout_s} s"
                )
            out += chunk
            self.rx_total += len(chunk)
            missing = self._missing()
        self._ser.timeout = 0
        waiting = self._ser.in_waiting
        if waiting and self._rx_expected is None:
            chunk = self._ser.read(waiting)
            out += chunk
            self.rx_total += len(chunk)
        return bytes(out) if self.connected else b""

    def close(self) -> None:
        try:
            self._ser.close()
        except Exception:  # noqa: BLE001 - closing a dead port must not raise
            pass

    def __repr__(self) -> str:
        return f"SerialLink({self.port!r}, baudrate={self.baudrate})"

"""Hardware interface of the brachiation robot: serial protocol codec, serial link, the
``HardwareInterface`` LeafSystem, an operator session, the software-in-the-loop bridge and the
processor-in-the-loop runner (``pil``: the ARM build on an emulated Cortex-M4F).

The protocol is specified in ``embedded/PROTOCOL.md``; ``brach_drake.hardware.protocol`` is its codec.
This package knows nothing of the simulator except through ports.
"""

from brach_drake.hardware.protocol import (  # noqa: F401
    PROTOCOL_VERSION,
    CommandError,
    CrcError,
    Fault,
    FramingError,
    GripperState,
    Hand,
    LinkLostError,
    LinkTimeoutError,
    McuResetError,
    MessageError,
    Mode,
    NackError,
    ProtocolError,
    TrajectoryError,
    VersionMismatchError,
)

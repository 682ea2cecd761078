"""Named layouts of structured vectors (a system's state or output): the one place where offsets live.

A :class:`Layout` lists named fields and their sizes; it gives each field's slice, reads a field from a
vector or from rows of logged vectors, writes fields, and views a vector with attribute access::

    STATE = Layout("PidState", i_pos=2, i_vel=2, e_v_prev=2, started=1)
    STATE.size                  # 7
    STATE.read(x, "i_pos")      # x[0:2]
    STATE.read(log, "started")  # log[:, 6] for a (n, 7) array of logged vectors
    STATE.view(x).i_pos         # the same as STATE.read(x, "i_pos")

Fields of size 1 read as scalars (columns of logs). Other modules use these names, never numbers.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Layout", "LayoutView", "SWING_STATE", "SWING_INPUT"]


class Layout:
    """Named fields of a flat vector, in order (see the module docstring)."""

    def __init__(self, name: str, groups: dict[str, tuple[str, str]] | None = None, **sizes: int):
        self.name = name
        self._slices: dict[str, slice] = {}
        self._index: dict[str, int | slice] = {}  # an int for size-1 fields (reads a scalar)
        offset = 0
        for field, n in sizes.items():
            if not (isinstance(n, int) and n >= 1):
                raise ValueError(f"Layout {name}: field {field!r} has size {n!r}; need an int >= 1")
            self._slices[field] = slice(offset, offset + n)
            self._index[field] = offset if n == 1 else slice(offset, offset + n)
            offset += n
        self.size = offset
        self._fields = tuple(self._slices)
        # groups: a name for the contiguous run of fields first..last (e.g. q = q1..q3), read as a slice
        for group, (first, last) in (groups or {}).items():
            if group in self._slices:
                raise ValueError(f"Layout {name}: group {group!r} has the name of a field")
            lo, hi = self.slice(first).start, self.slice(last).stop
            if hi <= lo:
                raise ValueError(f"Layout {name}: group {group!r} runs from {first!r} back to {last!r}")
            self._slices[group] = slice(lo, hi)
            self._index[group] = slice(lo, hi)

    @property
    def fields(self) -> tuple[str, ...]:
        """The fields, in order (groups are not fields)."""
        return self._fields

    def slice(self, field: str) -> slice:
        try:
            return self._slices[field]
        except KeyError:
            raise KeyError(f"{self.name} has no field {field!r}; fields: {', '.join(self._slices)}") from None

    def index(self, field: str) -> int:
        """The index of a size-1 field."""
        s = self.slice(field)
        if s.stop - s.start != 1:
            raise KeyError(f"{self.name}.{field} has size {s.stop - s.start}; use slice()")
        return s.start

    def read(self, values, field: str):
        """Field ``field`` of a vector (size-1 fields: a float), or of each row of a 2-D array of vectors."""
        if not isinstance(values, np.ndarray):
            values = np.asarray(values)
        if values.shape[-1] != self.size:
            raise ValueError(f"{self.name}: expected vectors of size {self.size}, got shape {values.shape}")
        try:
            i = self._index[field]
        except KeyError:
            raise KeyError(f"{self.name} has no field {field!r}; fields: {', '.join(self._slices)}") from None
        if values.ndim == 1:
            return float(values[i]) if isinstance(i, int) else values[i]
        return values[..., i]

    def write(self, values: np.ndarray, **fields) -> np.ndarray:
        """Set fields of the vector ``values`` in place; returns it."""
        for field, v in fields.items():
            values[self._index[field] if field in self._index else self.slice(field)] = v
        return values

    def zeros(self, **fields) -> np.ndarray:
        """A vector of this layout, zero except the given fields."""
        return self.write(np.zeros(self.size), **fields)

    def view(self, values) -> LayoutView:
        """Attribute access to the fields of one vector (read-only)."""
        return LayoutView(self, np.asarray(values, float))

    def __repr__(self) -> str:
        parts = ", ".join(f"{f}={self._slices[f].stop - self._slices[f].start}" for f in self._fields)
        return f"Layout({self.name!r}, {parts})"


class LayoutView:
    """One vector seen through its :class:`Layout`: ``view.q1`` is ``layout.read(values, "q1")``."""

    __slots__ = ("_layout", "_values")

    def __init__(self, layout: Layout, values: np.ndarray):
        self._layout, self._values = layout, values

    def __getattr__(self, field: str):
        return self._layout.read(self._values, field)


SWING_STATE = Layout(
    "SwingState", q1=1, q2=1, q3=1, v1=1, v2=1, v3=1,
    groups={"q": ("q1", "q3"), "v": ("v1", "v3"), "q_actuated": ("q2", "q3"), "v_actuated": ("v2", "v3")},
)
"""The swing state x = [q1, q2, q3, v1, v2, v3] (rad, rad/s; ``docs/model.md``): q1 the holding arm (passive),
q2 the offset angle, q3 body to swing arm. Groups: ``q``, ``v`` (all three), ``q_actuated``, ``v_actuated``
(the shoulders q2, q3). ``SWING_STATE.slice("v")`` is the slice of the velocities."""

SWING_INPUT = Layout("SwingInput", u2=1, u3=1)
"""The swing input u = [u2, u3] (N m): the two shoulder torques, on q2 and q3."""

"""CDR layouts of fixed-size ROS 2 messages, encoded and decoded for many rows at once (private).

A recording's topic carries one message type whose strings (frame ids, joint names) and array
lengths are the same in every message, so every message of the topic has the same bytes but for
its numbers: a numpy structured dtype over the serialized bytes (XCDR1, little endian: a 4-byte
encapsulation header, then every primitive aligned to its size counted from the end of the
header, strings as a ``uint32`` length with the NUL, sequences as a ``uint32`` count) encodes the
whole topic with one assignment per field. The tests check every layout against rosbags'
``serialize_cdr`` byte for byte.
"""

from __future__ import annotations

import numpy as np

from .errors import RecordingError

#: XCDR1 little endian (CDR_LE) encapsulation: what rmw writes before every message.
ENCAPSULATION = b"\x00\x01\x00\x00"


class CdrLayout:
    """The byte layout of one message type with fixed strings and array lengths.

    Build it field by field in the message definition's order (constants for strings, named
    columns for numbers), then :meth:`encode` rows of columns or :meth:`decode` messages.
    """

    def __init__(self) -> None:
        self._pos = 0  # relative to the end of the encapsulation header
        self._names: list[str] = []
        self._formats: list = []
        self._offsets: list[int] = []
        self._constants: list[tuple[int, bytes]] = [(0, ENCAPSULATION)]
        self._dtype: np.dtype | None = None
        self._template: np.ndarray | None = None

    # -- building -------------------------------------------------------------------------------

    def _align(self, size: int) -> None:
        self._pos += -self._pos % size

    def _constant(self, data: bytes, align: int) -> None:
        self._align(align)
        self._constants.append((4 + self._pos, data))
        self._pos += len(data)

    def _column(self, name: str, kind: str, n: int, array: bool = False) -> None:
        if name in self._names:
            raise ValueError(f"column {name!r} twice in one layout")
        size = np.dtype(kind).itemsize
        self._align(size)
        self._names.append(name)
        self._formats.append((kind, (n,)) if n > 1 or array else kind)
        self._offsets.append(4 + self._pos)
        self._pos += size * n

    def string(self, text: str) -> CdrLayout:
        """A constant ``string`` field."""
        data = text.encode("utf-8") + b"\x00"
        self._constant(np.uint32(len(data)).tobytes(), 4)
        self._constant(data, 1)
        return self

    def strings(self, texts) -> CdrLayout:
        """A constant ``string[]`` field."""
        self._constant(np.uint32(len(texts)).tobytes(), 4)
        for text in texts:
            self.string(text)
        return self

    def count(self, n: int) -> CdrLayout:
        """The ``uint32`` element count of a sequence (``T[]``) whose elements follow."""
        self._constant(np.uint32(n).tobytes(), 4)
        return self

    def float64(self, name: str, n: int = 1, sequence: bool = False) -> CdrLayout:
        """``float64`` (n = 1), ``float64[n]``, or with ``sequence`` a ``float64[]`` of n."""
        if sequence:
            self.count(n)
        if n:
            self._column(name, "<f8", n, array=sequence)
        return self

    def int32(self, name: str) -> CdrLayout:
        """An ``int32`` column."""
        self._column(name, "<i4", 1)
        return self

    def uint32(self, name: str) -> CdrLayout:
        """A ``uint32`` column."""
        self._column(name, "<u4", 1)
        return self

    def boolean(self, name: str) -> CdrLayout:
        """A ``bool`` column (one byte, 0 or 1)."""
        self._column(name, "u1", 1)
        return self

    def header(self, prefix: str, frame_id: str) -> CdrLayout:
        """A ``std_msgs/Header``: columns ``<prefix>sec`` and ``<prefix>nanosec``."""
        return self.int32(prefix + "sec").uint32(prefix + "nanosec").string(frame_id)

    # -- using ------------------------------------------------------------------------------

    @property
    def size(self) -> int:
        """Bytes of one serialized message."""
        return 4 + self._pos

    @property
    def dtype(self) -> np.dtype:
        """The structured dtype of one message's columns, over its bytes."""
        if self._dtype is None:
            self._dtype = np.dtype(
                {"names": self._names, "formats": self._formats, "offsets": self._offsets,
                 "itemsize": self.size}
            )  # fmt: skip
            template = np.zeros(self.size, np.uint8)
            for offset, data in self._constants:
                template[offset : offset + len(data)] = np.frombuffer(data, np.uint8)
            self._template = template
        return self._dtype

    @property
    def names(self) -> list[str]:
        """The columns, in the message's order."""
        return list(self._names)

    def encode(self, rows: int, columns: dict, out: np.ndarray | None = None) -> np.ndarray:
        """``rows`` messages (rows, size) uint8 from ``columns`` (each broadcast to its rows),
        into ``out`` when given (a (rows, size) uint8 array whose rows are contiguous: a
        column block of a wider table).

        Raises:
            KeyError: a column is missing.
        """
        dtype = self.dtype
        if out is None:
            out = np.empty((rows, self.size), np.uint8)
        out[:] = self._template
        view = out.view(dtype).reshape(rows)
        for name in self._names:
            view[name] = columns[name]
        return out

    def decode(self, data: np.ndarray, what: str) -> np.ndarray:
        """The columns of messages (rows, size) uint8, as a structured array (rows,).

        Raises:
            RecordingError: naming ``what``, when a message's constant bytes (its strings,
                counts, encapsulation) differ from this layout's.
        """
        dtype = self.dtype
        data = np.ascontiguousarray(data, np.uint8).reshape(-1, self.size)
        fixed = np.ones(self.size, bool)
        for offset, length in zip(self._offsets, (dtype[n].itemsize for n in self._names)):
            fixed[offset : offset + length] = False
        if data.size and not np.array_equal(data[:, fixed], np.broadcast_to(
            self._template[fixed], (data.shape[0], int(fixed.sum()))
        )):  # fmt: skip
            raise RecordingError(
                f"{what}: messages differ from coopctrl's layout (frame ids, names or sizes)"
            )
        return data.view(dtype).reshape(-1)

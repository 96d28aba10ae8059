"""Objects whose attributes are views of a few buffers that compiled kernels read and write.

A controller keeps its step's arrays, constants, estimate and clock in a few flat buffers
(``kern.*_LAYOUT``) so that one compiled call reads and writes them all, and many of its
attributes are views of those buffers. A plain copy would turn each view into an array of its
own, which the kernels would no longer write. :class:`BufferViews` copies and pickles such an
object with its buffers and, for each view of one, where it lies in it, and re-makes the views
in the copy's buffers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BufferViews"]


@dataclass(frozen=True)
class _View:
    """Where a view of one of the buffers lies in it (a copy's bookkeeping)."""

    buffer: str
    offset: int  # bytes from the buffer's start
    shape: tuple
    strides: tuple


class BufferViews:
    """A base whose ``copy.deepcopy`` and pickle keep its attributes' views of the buffers
    named in :attr:`_BUFFERS` views (of the copy's buffers), also inside tuples; attributes in
    :attr:`_NOT_COPIED` are copied as ``None`` and :meth:`_restored` rebuilds what they held."""

    #: The attributes holding the buffers (base arrays).
    _BUFFERS: tuple[str, ...] = ()
    #: Attributes a copy starts without (built again by :meth:`_restored`).
    _NOT_COPIED: tuple[str, ...] = ()

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        owners = {name: state[name] for name in self._BUFFERS if name in state}
        for name in self._NOT_COPIED:
            state[name] = None

        def where(x):
            if not isinstance(x, np.ndarray) or x.base is None:
                return None
            for name, buffer in owners.items():
                if x is not buffer and np.shares_memory(x, buffer):
                    start = buffer.__array_interface__["data"][0]
                    offset = x.__array_interface__["data"][0] - start
                    return _View(name, offset, x.shape, x.strides)
            return None

        for key, value in state.items():
            if isinstance(value, tuple):
                marked = tuple(where(x) or x for x in value)
                state[key] = marked if any(isinstance(x, _View) for x in marked) else value
            else:
                state[key] = where(value) or value
        return state

    def __setstate__(self, state: dict) -> None:
        def view(x):
            if not isinstance(x, _View):
                return x
            buffer = state[x.buffer]
            return np.lib.stride_tricks.as_strided(
                buffer.reshape(-1)[x.offset // buffer.itemsize :], x.shape, x.strides
            )

        for key, value in state.items():
            state[key] = tuple(view(x) for x in value) if isinstance(value, tuple) else view(value)
        self.__dict__.update(state)
        self._restored()

    def _restored(self) -> None:
        """After a copy or an unpickle: rebuild what was not copied."""

"""The team's messages: what the server and a robot send each other, and what breaks it.

Each step the server sends robot ``i`` a :data:`STATE` message on its state key and the robot
answers with a :data:`TORQUE` message on its torque key, both float64 in the machine's order,
their fields in the tables' order. The tables are the one place the layouts are written: the
server, the robot's Python answer (:func:`pack`, :func:`fields`) and the tests of the compiled
answer (``ControlStep.answer``, which the tests check byte for byte against :func:`pack`) read
them.
"""

from __future__ import annotations

import numpy as np

from ...errors import CoopCtrlError

#: A state message, server to robot, each step: (field, size); ``nq``/``nv`` the robot's.
STATE = (("step", 1), ("time", 1), ("q", "nq"), ("v", "nv"), ("wrench", 6))
#: A torque message, robot to server, answering a step: the step it answers, the torques, the
#: pose error ``x_o (-) x_d``, ``e/rho`` and ``rho`` (NaN for the leader), the safe mode (0, 1).
TORQUE = (("step", 1), ("tau", "nv"), ("pose_error", 6), ("xi", 6), ("rho", 6), ("safe_mode", 1))


def fields(message, nq: int, nv: int) -> dict[str, slice]:
    """Where each field of ``message`` (:data:`STATE`, :data:`TORQUE`) lies, in float64s, for a
    robot of ``nq`` and ``nv`` coordinates; ``"size"`` is the whole message's length."""
    sizes = {"nq": nq, "nv": nv}
    out, at = {}, 0
    for name, size in message:
        n = sizes.get(size, size)
        out[name] = slice(at, at + n)
        at += n
    out["size"] = at
    return out


def pack(message, nq: int, nv: int, **values) -> bytes:
    """``message``'s bytes from its fields' values (scalars or arrays of their sizes)."""
    where = fields(message, nq, nv)
    out = np.empty(where.pop("size"))
    for name, at in where.items():
        out[at] = values[name]
    return out.tobytes()


_STOP = -1.0  # a state message whose step is this ends a robot process
_STOP_MESSAGE = np.array([_STOP]).tobytes()
# ... and one that starts with this ends it with the server's reason: [tag, exit status]
# then the reason's UTF-8 text (the robot's process exits with that status, saying why)
_REFUSED = np.array([-2.0]).tobytes()


class ProtocolError(CoopCtrlError):
    """A message that breaks the team's protocol (malformed, out of sequence, a second answer
    for one step): a failure naming the sender, never a silent substitution."""


#: What a robot's settings answer adds (not compared by the handshake): its secret (hex) and,
#: once it runs, its filter.
_RUN_STATE = ("secret", "filter", "filter_alpha", "loop_gain")
#: The size of a robot process's secret [bytes].
_SECRET_BYTES = 16


class RobotLostError(CoopCtrlError):
    """A robot process sent no torque in time (it died, or never started): a failure."""


class ServerStallError(CoopCtrlError):
    """Real time: no robot was heard from for the watchdog while the server kept its ticks (its
    Zenoh session stalled: connections held open to its port do that): a failure of the
    server's side, not of a robot. (A server late to its own ticks resumes instead.)"""

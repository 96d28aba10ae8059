"""The team's messages: what the server and a robot send each other, and what breaks it."""

from __future__ import annotations

import numpy as np

from ...errors import (
    CoopCtrlError,
)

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

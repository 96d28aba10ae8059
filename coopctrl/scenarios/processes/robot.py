"""A robot's process: its controller from the offline constants, its own keys only, served
to the plant server until it stops it (:func:`run_robot`)."""

from __future__ import annotations

import json
import math
import secrets
import threading
import time

import numpy as np

from ...errors import (
    ConfigurationError,
    CoopCtrlError,
    SensorFaultError,
)
from .keys import TeamKeys
from .protocol import (
    _REFUSED,
    _SECRET_BYTES,
    _STOP_MESSAGE,
    STATE,
    TORQUE,
    ProtocolError,
    RobotLostError,
    fields,
    pack,
)
from .teams import process_team
from .transport import _connect, _zenoh, settings_key, state_key, torque_key, zenoh_config


def run_robot(
    cfg, team: str, index: int, connect: str, keys: TeamKeys, delay: int = 1,
    idle_timeout: float = 60.0,
) -> int:  # fmt: skip
    """Robot ``index``'s process: its controller from the offline constants, subscribed to its
    own state key only, until the server says stop; it answers on :func:`settings_key` with
    what its controller was built from (the server's handshake). It listens on no port: it
    connects to the server, whose access control is the only way in. Returns the steps it answered.

    Args:
        cfg: the settings (a follower's: its offline constants only). team: the team's name.
        index: 0 (the leader) or 1. connect: the server's endpoint. keys: the team's
            :class:`TeamKeys`. delay: its readings' age in steps. idle_timeout: [s].

    Raises:
        RobotLostError: no sample from the server for ``idle_timeout`` seconds (it is not
            there, or it died).
    """
    zenoh = _zenoh()
    served = process_team(cfg)
    controller = served.controller(index, delay)
    nq, nv = controller.robot.nq, controller.robot.nv
    session = _connect(zenoh, zenoh_config(keys, index, connect=[connect]), connect, index,
                       idle_timeout)  # fmt: skip
    done = threading.Event()
    answered = [0]
    last_step = [-1.0]  # the steps grow (by one in lockstep; real time may drop a state)
    failure: list[CoopCtrlError] = []
    last = [time.monotonic()]
    publisher = session.declare_publisher(torque_key(team, index))
    secret = secrets.token_bytes(_SECRET_BYTES)  # told the server only, attached to each torque
    state = fields(STATE, nq, nv)
    size = state["size"]
    has_xi = hasattr(controller, "normalized_error")
    has_rho = hasattr(controller, "performance_bound")

    def on_state(sample) -> None:
        raw = sample.payload.to_bytes()
        last[0] = time.monotonic()
        if done.is_set():
            return
        if raw == _STOP_MESSAGE:
            done.set()
            return
        if raw[:8] == _REFUSED and len(raw) >= 16:  # stopped by the server, which says why
            status = np.frombuffer(raw[8:16], dtype=np.float64)[0]
            why = bytes(raw[16:]).decode("utf-8", "replace")
            kind = ConfigurationError if status == 2.0 else ProtocolError
            failure.append(kind(f"robot {index}: the plant server stopped it: {why}"))
            done.set()
            return
        answer = controller._answer_message(raw, last_step[0])  # a regular step, in one call
        if answer is not None:
            reply, last_step[0] = answer
        else:  # anything else, through the controller's step and the checks below
            reply = python_answer(raw)
            if reply is None:
                return
        try:
            publisher.put(reply, attachment=secret)
        except Exception:  # zenoh's ZError: the session closed under a late callback
            if done.is_set():
                return
            raise
        answered[0] += 1

    def python_answer(raw: bytes) -> bytes | None:
        """The answer to a state message through the controller's step, or ``None`` after a
        failure (recorded; the process stops)."""
        k = math.nan
        if len(raw) == 8 * size:  # one copy, which q, v and F are views of
            data = np.frombuffer(raw, dtype=np.float64).copy()
            k = data.item(0)
        if not (math.isfinite(k) and k > last_step[0] and k == int(k)):
            whole = len(raw) % 8 == 0 and len(raw) > 0
            first = np.frombuffer(raw[:8], dtype=np.float64)[0] if whole else "none"
            failure.append(ProtocolError(
                f"robot {index}: a state message from the plant server after step"
                f" {int(last_step[0])} of {len(raw)} bytes (expected {8 * size}) for step"
                f" {first}: malformed or out of sequence, the process stops"
            ))  # fmt: skip
            done.set()
            return
        last_step[0] = k
        q, v, F = data[state["q"]], data[state["v"]], data[state["wrench"]]
        try:
            tau = controller.step(data.item(1), q, v, F)
        except CoopCtrlError as exc:  # refused: the process stops and says why
            exc.args = (f"robot {index} at step {int(k)}: {exc}",)
            failure.append(exc)
            done.set()
            return
        xi = controller.normalized_error() if has_xi else None
        rho = controller.performance_bound() if has_rho else None
        return pack(TORQUE, nq, nv, step=k, tau=tau, pose_error=controller.last_error,
                    xi=np.nan if xi is None else xi, rho=np.nan if rho is None else rho,
                    safe_mode=float(controller.faults.safe_mode))  # fmt: skip

    settings = {**served.settings(index), "delay": delay}

    def on_settings(query) -> None:  # the handshake, and after the run its filter
        flt = controller.wrench_filter
        gain = controller.loop_gain
        answer = {**settings, "secret": secret.hex(), "filter": None if flt is None else repr(flt),
                  "filter_alpha": getattr(flt, "alpha", None),
                  "loop_gain": None if gain is None else float(gain)}  # fmt: skip
        query.reply(query.key_expr, json.dumps(answer))

    session.declare_queryable(settings_key(team, index), on_settings)
    session.declare_subscriber(state_key(team, index), on_state)
    token = session.liveliness().declare_token(f"coopctrl/{team}/alive/{index}")
    try:
        while not done.wait(0.5):
            if time.monotonic() - last[0] > idle_timeout:
                raise RobotLostError(
                    f"robot {index}: no sample from the plant server at {connect} for"
                    f" {idle_timeout:g} s (it is not running, or it died)"
                )
    finally:
        done.set()  # callbacks still running under the closing session answer no more
        token.undeclare()
        session.close()
    if failure:
        raise failure[0]
    if controller.faults.safe_mode:
        raise SensorFaultError(f"robot {index}: {controller.faults.reason}")
    return answered[0]

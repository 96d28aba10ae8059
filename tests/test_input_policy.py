"""The input policy of a step (README, *Safe on its own*): the same for q, v and the wrench, at
every step, on the compiled path and on Python's."""

from __future__ import annotations

import numpy as np
import pytest

from coopctrl import DimensionError
from coopctrl.scenarios.youbots3d import Youbots3DConfig, build

HOLD = Youbots3DConfig(hold=100.0)

#: kinds a step converts exactly, with the float64 array they stand for
CONVERTED = {
    "big-endian float64": (lambda x: x.astype(">f8"), lambda x: x),
    "float32": (lambda x: x.astype(np.float32), lambda x: x.astype(np.float32).astype(float)),
    "int64": (lambda x: np.round(x).astype(np.int64), lambda x: np.round(x)),
}
#: kinds a step refuses
REFUSED = {
    "complex": lambda x: x.astype(complex),
    "bool": lambda x: x > 0,
    "str": lambda x: x.astype(str),
    "object": lambda x: x.astype(object),
    "list": list,
    "None": lambda x: None,
    "column": lambda x: x[:, None],
}


def _measurements():
    setup = build(HOLD, "exact")
    q, v = setup.plant.robot_state(1)
    F = np.round(setup.plant.last_wrenches[1] * 1024) / 1024  # quantized: plausible if swapped
    return {"q": q, "v": v, "wrench": F}


def _follower():
    return build(HOLD, "exact").controllers[1]


@pytest.mark.parametrize("which", ["q", "v", "wrench"])
@pytest.mark.parametrize("kind", sorted(CONVERTED))
def test_converted_kinds_step_as_their_float64_array(which, kind):
    """Steps 0 to 5 (the compiled step from step 2 on): a converted input gives torques
    bit-equal to a twin's given the float64 array it stands for."""
    given, standing_for = CONVERTED[kind]
    m, rng = _measurements(), np.random.default_rng(0)
    a, b = _follower(), _follower()
    for n in range(6):
        x = dict(m, wrench=m["wrench"] + np.round(rng.normal(scale=0.05, size=6) * 1024) / 1024)
        ref = dict(x, **{which: standing_for(x[which])})
        tau_a = a.step(n * 1e-3, ref["q"], ref["v"], ref["wrench"])
        tau_b = b.step(
            n * 1e-3, *(given(x[k]) if k == which else x[k] for k in ("q", "v", "wrench"))
        )
        assert np.array_equal(tau_a, tau_b), n
    assert a.compiled_steps > 0  # the twin's later steps were compiled ones


@pytest.mark.parametrize("which", ["q", "v", "wrench"])
@pytest.mark.parametrize("kind", sorted(REFUSED))
def test_refused_kinds_raise_the_same_error_at_every_step_and_change_nothing(which, kind):
    """At steps 0, 1, 2 and 5 the refused input is a DimensionError naming the argument, and
    the controller's next torques are bit-equal to a twin's that never saw the call."""
    m = _measurements()
    a, b = _follower(), _follower()
    for n in range(6):
        if n in (0, 1, 2, 5):
            bad = dict(m, **{which: REFUSED[kind](m[which])})
            with pytest.raises(DimensionError, match=which):
                b.step(n * 1e-3, bad["q"], bad["v"], bad["wrench"])
        assert np.array_equal(a.step(n * 1e-3, **m), b.step(n * 1e-3, **m)), n


def test_a_refused_time_is_a_clock_error_at_every_step():
    from coopctrl import ClockError

    m = _measurements()
    c = _follower()
    for n in range(4):
        with pytest.raises(ClockError, match="t must be a real number"):
            c.step(None, **m)
        c.step(n * 1e-3, **m)

"""examples/multirate.py's wrapper is what it says: with M = 1 it is the controller itself, and
with M = 2 the call between two samples sees the sample's y and yr, whatever it is given."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from darcgen.build.driver import sample_inputs
from darcgen.pipeline import build_controller
from darcgen.shape import Shape

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "multirate.py"


def _example():
    spec = importlib.util.spec_from_file_location("multirate", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_multirate_holds_the_measurement_between_samples():
    multirate = _example().Multirate
    shape = Shape(3, 1, 1)
    ctl = build_controller(shape, "ex_multirate", prefer="numpy")
    P, (c,) = sample_inputs(shape, 1)
    y2, yr2 = c.y + 0.5, np.asarray(c.yr) + 0.25
    once = multirate(ctl, 1)
    for y, yr in ((c.y, c.yr), (y2, yr2)):  # M = 1: every call is a sample
        got, want = once.step(c.x, y, yr, c.q, P, c.dt), ctl.step(c.x, y, yr, c.q, P, c.dt)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1] == want[1]
    twice = multirate(ctl, 2)
    first = twice.step(c.x, c.y, c.yr, c.q, P, c.dt)
    between = twice.step(first[0], y2, yr2, c.q, P, c.dt)  # not a sample: c.y, c.yr held
    np.testing.assert_array_equal(between[0], ctl.step(first[0], c.y, c.yr, c.q, P, c.dt)[0])
    assert not np.array_equal(between[0], ctl.step(first[0], y2, yr2, c.q, P, c.dt)[0])
    sample = twice.step(between[0], y2, yr2, c.q, P, c.dt)  # the next sample reads y2
    np.testing.assert_array_equal(sample[0], ctl.step(between[0], y2, yr2, c.q, P, c.dt)[0])

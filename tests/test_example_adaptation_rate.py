"""examples/adaptation_rate.py measures what it says: at scale 1 its nominal figure is the
case's own run, its scaling touches only the a-entries of Gamma, and on the VCM's sampled design
the two families pull apart (method.md section 22.7): a faster a-adaptation corrects a
reduced-family plant's parametric error and loses accuracy on the 12th-order truth."""

from __future__ import annotations

import numpy as np
import pytest
from scripts import load_script

from darcgen.cases import runs
from darcgen.study import vcm


def _example():
    return load_script("examples/adaptation_rate.py")


def test_the_scaling_touches_only_gamma_a():
    example, model = _example(), vcm.sampled_model()
    s, gamma = model.shape, model.shape.param_slices["gamma"]
    P = example.scaled(model, 10.0).P  # noqa: N806
    is_a = np.array([name.startswith("-a") for name in s.theta_names()])
    assert is_a.sum() == s.n
    np.testing.assert_array_equal(P[gamma][is_a], 10.0 * model.P[gamma][is_a])
    np.testing.assert_array_equal(np.delete(P, np.arange(gamma.start, gamma.stop)[is_a]),
                                  np.delete(model.P, np.arange(gamma.start, gamma.stop)[is_a]))


def test_faster_a_adaptation_helps_the_reduced_family_and_hurts_the_truth():
    example, model = _example(), vcm.sampled_model()
    slow, fast = (example.e_m(model, 1, scale) for scale in (1.0, 10.0))
    assert slow["nominal"][0] == pytest.approx(runs.metrics(model, runs.run(model))["e_M"],
                                               rel=1e-12)  # fmt: skip
    assert fast["reduced"][0] < 0.8 * slow["reduced"][0]
    assert fast["nominal"][0] > 2.0 * slow["nominal"][0]


def test_the_horizon_reaches_the_runs():
    example, model = _example(), vcm.sampled_model()
    short = example.e_m(model, 0, 1.0, horizon=0.0005)  # inside the seek, before the 20 ms max
    assert short["reduced"] == short["full"] == []
    trial = model.with_simulation(horizon=0.0005)
    expected = runs.metrics(model, runs.run(trial))["e_M"]
    assert short["nominal"][0] == pytest.approx(expected, rel=1e-12)
    assert expected < 0.9 * runs.metrics(model, runs.run(model))["e_M"]

"""examples/sampled_identifier.py (docs/method.md section 22.9): its map from the ZOH model back
to theta is exact on a plant of the design model's structure, and on a reduced-family member
its fit removes most of the first seek's parametric error."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scripts import ROOT, load_script

from darcgen.cases import runs
from darcgen.exceptions import ParameterError
from darcgen.study import vcm


@pytest.fixture(scope="module")
def setting():
    model = vcm.sampled_model(vcm.SINGLE_RATE_CASE)
    return load_script("examples/sampled_identifier.py"), model, vcm.Study.default()


def _member(model, study, index):
    return vcm._in_case_units(model, study.plant("reduced", index, vcm.DEFAULT_SEED))


def test_the_zoh_model_maps_back_to_the_member_s_theta(setting) -> None:
    example, model, study = setting
    plant = _member(model, study, 389)
    sampled = control.sample_system(plant, model.simulation().ts, "zoh")
    num, den = (np.ravel(v[0][0]) for v in control.tfdata(control.ss2tf(sampled)))
    a, b = den[1:] / den[0], np.r_[np.zeros(den.size - num.size), num][1:] / den[0]
    np.testing.assert_allclose(example.continuous_theta(model, a, b),
                               model.structure_theta(plant), rtol=1e-6)  # fmt: skip
    assert example.continuous_theta(model, np.array([0.5, 0.0, 0.0, 0.0]), b) is None  # z = -0.5


def test_the_fit_removes_most_of_a_member_s_parametric_error(setting) -> None:
    example, model, study = setting
    plant = _member(model, study, 389)
    shipped = runs.metrics(model, runs.run(model, plant))["e_M"]
    res, used = example.run(model, plant)
    assert res.stable and used > 0
    assert runs.metrics(model, res)["e_M"] < 0.3 * shipped


def test_structure_theta_refuses_another_order(setting) -> None:
    _, model, study = setting
    with pytest.raises(ParameterError, match=r"order 2 and relative degree 2 in the design "
                                             r"model's structure, which has \(4, 2\)"):
        model.structure_theta(control.tf([1.0], [1.0, 2.0, 1.0]))
    with pytest.raises(ParameterError, match="order 5 and relative degree 4"):  # 7 coefficients
        model.structure_theta(control.tf([1.0, 1.0], [1.0, 5.0, 10.0, 10.0, 5.0, 1.0]))


@pytest.fixture(scope="module")
def multirate():
    return vcm.sampled_model(ROOT / "examples" / "cases" / "vcm_multirate.toml")


def test_structure_theta_clips_only_when_asked(setting) -> None:
    """A plant with b 30 % above the design model's is outside the +-10 % box: clip=False gives
    its theta, the default the box's edge."""
    _, model, study = setting
    design = vcm._in_case_units(model, study.design.sys)
    sl = model.shape.param_slices
    outside = model.structure_theta(control.ss(design.A, 1.3 * design.B, design.C, 0.0),
                                    clip=False)  # fmt: skip
    b = slice(model.shape.n, model.shape.ntheta)
    np.testing.assert_allclose(outside[b], 1.3 * model.theta[b], rtol=1e-9)
    assert np.all(outside[b] > model.P[sl["theta_max"]][b])
    np.testing.assert_array_equal(model.structure_theta(control.ss(design.A, 1.3 * design.B,
                                                                   design.C, 0.0))[b],
                                  model.P[sl["theta_max"]][b])  # fmt: skip


def test_two_inputs_per_sample_fit_the_member_exactly(setting, multirate) -> None:
    """At [simulation].multirate = 2 the model with two input coefficients per past sample is
    exact on a reduced member: the last fit's theta is the member's (method.md section
    22.10), and the first seek's error falls below the plain run's."""
    example, _, study = setting
    plant = _member(multirate, study, 389)
    ctl = example.Identified(multirate, example.build_controller(multirate.shape,
                                                                 multirate.case.name),
                             (0.5, 5.0), 4, margin=0.5)  # fmt: skip
    res = runs.run(multirate, plant, ctl=ctl)
    assert ctl.rate == 2 and ctl.used > 0 and ctl.theta is not None
    np.testing.assert_allclose(ctl.theta, multirate.structure_theta(plant), rtol=1e-6)
    plain = runs.metrics(multirate, runs.run(multirate, plant))["e_M"]
    assert runs.metrics(multirate, res)["e_M"] < 0.5 * plain


def test_the_box_test_refuses_the_fits_of_12th_order_plants(setting, multirate) -> None:
    """Where an order-4 fit of a 12th-order plant maps to a real model, its theta lies far
    outside the box (clipped, every entry at an end): with margin 0.5 none is used."""
    example, _, study = setting
    plants = [vcm._in_case_units(multirate, study.plant("full", i, vcm.DEFAULT_SEED))
              for i in range(4)]  # fmt: skip
    mapped = [p for p in plants if example.run(multirate, p)[1] > 0]
    assert mapped
    assert all(example.run(multirate, p, margin=0.5)[1] == 0 for p in mapped)


def test_a_nanometre_of_measurement_noise_leaves_no_fit_to_use(setting, multirate) -> None:
    """The fit's exactness is the samples' (method.md section 22.10): with 1 nm RMS of noise
    on y ([simulation].noise) the member's fits are refused where the noiseless run's are
    used."""
    example, _, study = setting
    plant = _member(multirate, study, 389)
    assert example.run(multirate, plant, margin=0.5)[1] > 0
    assert example.run(multirate.with_simulation(noise=0.001), plant, margin=0.5)[1] == 0

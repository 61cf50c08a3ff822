"""examples/sampled_identifier.py (docs/method.md section 22.9): its map from the ZOH model back
to theta is exact on a plant of the design model's structure, and on a reduced-family member
its fit removes most of the first seek's parametric error."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scripts import load_script

from darcgen.cases import runs
from darcgen.exceptions import ParameterError
from darcgen.study import vcm


@pytest.fixture(scope="module")
def setting():
    return load_script("examples/sampled_identifier.py"), vcm.sampled_model(), vcm.Study.default()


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

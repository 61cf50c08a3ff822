"""examples/identifier_elsewhere.py measures what it says (method.md section 23): the table it
adds is a valid [identifier], its rows are the case's runs with and without it, and the
member's-own-theta row is refused for a family beyond the design model's structure."""

from __future__ import annotations

import dataclasses

import pytest
from scripts import load_script

from darcgen.cases import runs
from darcgen.exceptions import ParameterError


@pytest.fixture(scope="module")
def example():
    return load_script("examples/identifier_elsewhere.py")


def test_the_added_table_fits_inside_the_move(example, requires_cc):
    model = example.identified(example.EXAMPLES / "stage.toml")
    spec, sim = model.case.identifier, model.case.simulation
    assert spec.noise == pytest.approx(abs(model.case.reference.height) * 1e-6)
    assert 0 < spec.window[0] < spec.window[1] <= sim.horizon
    first = runs.run(model, model.plant_sample(0))
    assert first.fits > 0  # a plant of the design's structure: its fits pass both tests
    plain = dataclasses.replace(model, case=dataclasses.replace(model.case, identifier=None))
    e = [runs.metrics(model, runs.run(m, model.plant_sample(0)))["e_M"] for m in (plain, model)]
    row = example.figures(model, 1)
    assert row == f"{e[1]:.4g} / {e[1]:.4g} (0 lost), fits on 1 of 1"
    assert example.figures(plain, 1).startswith(f"{e[0]:.4g} / ")


def test_a_family_beyond_the_structure_has_no_own_theta_row(example):
    model = example.identified(example.EXAMPLES / "flex_axis.toml")  # a 6th-order modal family
    with pytest.raises(ParameterError, match="order 6"):
        example.figures(model, 1, "truth")

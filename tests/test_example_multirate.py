"""examples/multirate.py measures what it says: its M = 1 row is the case's own run, and its
rows at M > 1 are the case with [simulation].multirate = M, which on the VCM's sampled design
buys nominal accuracy (method.md section 22.6)."""

from __future__ import annotations

import pytest
from scripts import load_script

from darcgen.cases import load, runs
from darcgen.cases.schema import CASES_DIR


def _example():
    return load_script("examples/multirate.py")


def test_the_example_rows_are_the_case_at_each_input_rate():
    example = _example()
    model = load(CASES_DIR / "vcm_sampled.toml").build()
    assert model.simulation().multirate == 1
    one, two = example.table(model, (1, 2))
    assert one["e_M"] == pytest.approx(runs.metrics(model, runs.run(model))["e_M"], rel=1e-12)
    assert example.at_rate(model, 2).simulation().update == pytest.approx(
        model.simulation().ts / 2, rel=1e-12)
    assert one["verdict"] == two["verdict"] == "stable"
    assert two["e_M"] < 0.9 * one["e_M"] and two["L2_e"] < one["L2_e"]

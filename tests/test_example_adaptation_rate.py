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
    example, model = _example(), vcm.sampled_model(vcm.SINGLE_RATE_CASE)
    s, gamma = model.shape, model.shape.param_slices["gamma"]
    P = example.scaled(model, 10.0).P  # noqa: N806
    is_a = np.array([name.startswith("-a") for name in s.theta_names()])
    assert is_a.sum() == s.n
    np.testing.assert_array_equal(P[gamma][is_a], 10.0 * model.P[gamma][is_a])
    np.testing.assert_array_equal(np.delete(P, np.arange(gamma.start, gamma.stop)[is_a]),
                                  np.delete(model.P, np.arange(gamma.start, gamma.stop)[is_a]))


def test_faster_a_adaptation_helps_the_reduced_family_and_hurts_the_truth():
    """Over ten reduced-family plants the median e_M falls (a single plant may not: the
    shipped set already adapts -a_1 ten times faster than the search's, method.md 22.8)."""
    example, model = _example(), vcm.sampled_model(vcm.SINGLE_RATE_CASE)
    slow, fast = (example.e_m(model, 10, scale) for scale in (1.0, 10.0))
    assert slow["nominal"][0] == pytest.approx(runs.metrics(model, runs.run(model))["e_M"],
                                               rel=1e-12)  # fmt: skip
    assert np.median(fast["reduced"]) < 0.8 * np.median(slow["reduced"])
    assert fast["nominal"][0] > 2.0 * slow["nominal"][0]


def test_the_horizon_reaches_the_runs():
    example, model = _example(), vcm.sampled_model(vcm.SINGLE_RATE_CASE)
    short = example.e_m(model, 0, 1.0, horizon=0.0005)  # inside the seek, before the 20 ms max
    assert short["reduced"] == short["full"] == []
    trial = model.with_simulation(horizon=0.0005)
    expected = runs.metrics(model, runs.run(trial))["e_M"]
    assert short["nominal"][0] == pytest.approx(expected, rel=1e-12)
    assert expected < 0.9 * runs.metrics(model, runs.run(model))["e_M"]


def test_named_entries_and_the_damping_touch_only_themselves():
    example, model = _example(), vcm.sampled_model(vcm.SINGLE_RATE_CASE)
    s = model.shape
    gamma, d = s.param_slices["gamma"], s.param_slices["d"]
    j = s.theta_names().index("-a_1")
    P = example.scaled(model, 10.0, ["-a_1"], [0.0, 5e-4, 3e-7]).P  # noqa: N806
    want = model.P.copy()
    want[gamma.start + j] *= 10.0
    want[d] = [0.0, 5e-4, 3e-7]
    np.testing.assert_array_equal(P, want)
    with pytest.raises(ValueError, match="no theta entry"):
        example.scaled(model, 1.0, ["a_9"])
    with pytest.raises(ValueError, match="needs 3 values"):
        example.scaled(model, 1.0, damping=[1.0])


def test_the_damping_and_the_seed_reach_the_runs():
    """d_2 D_2^2 + d_3 D_3^2 in sigma_2, sigma_3 (method.md section 22.8) moves the nominal
    run; another seed draws other plants."""
    example, model = _example(), vcm.sampled_model(vcm.SINGLE_RATE_CASE)
    plain = example.e_m(model, 1, 1.0)
    undamped = example.e_m(model, 0, 1.0, damping=[0.0, 0.0, 0.0])
    damped = example.e_m(model, 0, 1.0, damping=[0.0, 5e-4, 3e-7])
    assert damped["nominal"][0] < 0.97 * undamped["nominal"][0]
    other = example.e_m(model, 1, 1.0, seed=99)
    assert other["nominal"] == plain["nominal"]
    assert other["reduced"] != plain["reduced"] and other["full"] != plain["full"]


def test_a_member_s_own_theta_is_its_parametric_error_removed():
    """--start truth (method.md section 22.9): the design model as a member has the design
    model's theta; a reduced member's start removes most of its first seek's error."""
    example, model = _example(), vcm.sampled_model(vcm.SINGLE_RATE_CASE)
    study = vcm.Study.default()
    design_as_member = vcm._in_case_units(model, study.design.sys)
    np.testing.assert_allclose(model.structure_theta(design_as_member), model.theta,
                               rtol=1e-9)  # fmt: skip
    shipped, known = (example.e_m(model, 6, 1.0, start=start) for start in ("design", "truth"))
    assert known["nominal"] == shipped["nominal"] and known["full"] == shipped["full"]
    assert max(known["reduced"]) < 0.7 * max(shipped["reduced"])


def test_another_case_file_runs_on_the_same_plants(tmp_path, monkeypatch, capsys):
    """--case (method.md section 22.10): another case file's design runs on the study's plants
    (here the shipped one without its damping, which moves the nominal run); a file that does
    not load is one error line, exit 2, before any run."""
    example = _example()
    text = vcm.SINGLE_RATE_CASE.read_text().replace(
        'extends = "vcm.toml"', f'extends = "{vcm.SINGLE_RATE_CASE.parent / "vcm.toml"}"')
    assert "d = [0.0, 1e-4, 0.0]" in text
    other = tmp_path / "undamped.toml"
    other.write_text(text.replace("d = [0.0, 1e-4, 0.0]", "d = [0.0, 0.0, 0.0]"))
    model = vcm.sampled_model(other)
    got = example.e_m(model, 0, 1.0)["nominal"][0]
    assert got == pytest.approx(runs.metrics(model, runs.run(model))["e_M"], rel=1e-12)
    assert got != example.e_m(vcm.sampled_model(vcm.SINGLE_RATE_CASE), 0, 1.0)["nominal"][0]
    monkeypatch.setattr("sys.argv", ["adaptation_rate.py", "--case", str(tmp_path / "no.toml")])
    with pytest.raises(SystemExit) as stop:
        example.main()
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "error:" in err[-1] and "no.toml" in err[-1]

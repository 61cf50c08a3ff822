"""Servo plants through the case format: [design_model], [plant].delay, [units.define],
[box].floor, and the three example plants through design, simulate and montecarlo by the CLI."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from darcgen.cases import load, parse
from darcgen.cases.runs import run
from darcgen.cli import main
from darcgen.exceptions import CaseError
from darcgen.plant import theta_true

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "cases"
SERVO = ("dc_motor.toml", "third_order.toml")
HDD = (EXAMPLES / "hdd_servo.toml").read_text()


def _case(text: str, name: str = "t.toml"):
    return parse(text, name, stem="t", directory=EXAMPLES)


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new)


def _hdd_modes(modes: str, design: str | None = None) -> str:
    """hdd_servo.toml designed on ``modes`` (or the [design_model] lines ``design``), with
    observer poles and gamma resized for an order-4 design model when it has two modes."""
    text = _edit(HDD, "modes = [0]", design or f"modes = {modes}")
    if modes.count(",") == 1:
        text = re.sub(r"(?m)^observer_poles = .*$", "observer_poles = [-2.0, -3.0, -4.0, -5.0]",
                      text)  # fmt: skip
        text = re.sub(r"(?m)^gamma = .*$", "gamma = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", text)
    return text


# -- the example plants by the CLI alone ---------------------------------------------------------


@pytest.mark.parametrize("name", SERVO)
def test_example_goes_through_the_cli(tmp_path: Path, name: str, capsys) -> None:
    """design, simulate and montecarlo (3 plants, one job) of the shipped example: every run
    stable, in the case's sampled mode."""
    case, stem = str(EXAMPLES / name), name.removesuffix(".toml")
    assert main(["design", case, "--out", str(tmp_path / "d")]) == 0
    record = json.loads((tmp_path / "d" / f"{stem}_params.json").read_text())
    assert record["design_model"]["from"] == "[plant]"
    assert main(["simulate", case, "--out", str(tmp_path / "s")]) == 0
    sim = json.loads((tmp_path / "s" / f"{stem}_simulation.json").read_text())
    assert sim["mode"] == "sampled" and sim["verdict"] == "stable"
    assert 0.0 < sim["metrics"]["e_M"] < 0.5 * load(case).reference.height
    assert main(["montecarlo", case, "--out", str(tmp_path / "m"), "--samples", "3",
                 "--jobs", "1"]) == 0  # fmt: skip
    mc = json.loads((tmp_path / "m" / f"{stem}_montecarlo.json").read_text())
    assert mc["summary"]["stable"] == 3
    capsys.readouterr()


@pytest.mark.parametrize("name", SERVO)
def test_example_loop_is_stable_by_the_linearized_sampled_loop(name: str) -> None:
    """Stable by the spectral radius of one sampled period (tune's screen), not only over the
    simulated horizon, which can hide a slow growth."""
    from darcgen.cases.tune import screen
    from darcgen.pipeline import build_controller

    model = load(EXAMPLES / name).build()
    assert screen(model, build_controller(model.shape, model.case.name), model.P) < 0.0


def test_the_hdd_example_is_stable_through_the_cli(tmp_path: Path, capsys) -> None:
    """hdd_servo.toml's tuned gains (darcgen tune): the linearized sampled loop on the truth,
    delay included, has spectral radius < 1, the 40 ms run is stable, and so are Monte Carlo
    plants of its modal family, by the CLI alone."""
    from darcgen.cases.tune import screen
    from darcgen.pipeline import build_controller

    case = str(EXAMPLES / "hdd_servo.toml")
    assert "STATUS: stable" in HDD and "NO STABLE DESIGN" not in HDD
    assert main(["design", case, "--out", str(tmp_path / "d")]) == 0
    record = json.loads((tmp_path / "d" / "hdd_servo_params.json").read_text())
    assert record["design_model"]["from"] == "[design_model]"
    assert main(["simulate", case, "--out", str(tmp_path / "s")]) == 0
    sim = json.loads((tmp_path / "s" / "hdd_servo_simulation.json").read_text())
    assert sim["mode"] == "sampled" and sim["verdict"] == "stable"
    assert sim["metrics"]["settling_time"] is not None
    model = load(case).build()
    assert model.delay > 0.0 and model.case.family.kind == "modal"
    assert -0.05 < screen(model, build_controller(model.shape, model.case.name), model.P) < 0.0
    assert main(["montecarlo", case, "--out", str(tmp_path / "m"), "--samples", "3",
                 "--jobs", "1"]) == 0  # fmt: skip
    mc = json.loads((tmp_path / "m" / "hdd_servo_montecarlo.json").read_text())
    assert mc["summary"]["stable"] == 3
    capsys.readouterr()


# -- [design_model] ------------------------------------------------------------------------------


def test_design_model_modes_picks_modes_of_the_plant() -> None:
    """modes = [0, 1] of the HDD plant: the design model is A_0/s^2 + A_1/(s^2 + 2 z w s + w^2),
    whose -a, b are written out here by hand (internal units: residues x 2e-5 for A -> uA20,
    the case's internal input unit of 20 uA)."""
    model = _case(_hdd_modes("[0, 1]")).build()
    a0, a1 = 4.7e4 * 2e-5, -1.4e4 * 2e-5
    w, z = 28.27, 0.015
    minus_a = [-2 * z * w, -(w**2), 0.0, 0.0]  # s^2 (s^2 + 2 z w s + w^2)
    b = [a0 + a1, 2 * z * w * a0, a0 * w**2]
    np.testing.assert_allclose(model.theta, minus_a + b, rtol=1e-9, atol=1e-9)
    assert model.truth.nstates == 10 and model.design.nstates == 4
    rigid = load(EXAMPLES / "hdd_servo.toml").build()  # the shipped case: the rigid body alone
    np.testing.assert_allclose(rigid.theta, [0.0, 0.0, a0], rtol=1e-12, atol=1e-12)


def test_design_model_written_out_equals_the_modes() -> None:
    """A [design_model] written in full (the same modes) builds the same design."""
    for modes, written in (("[0]", "residues = [4.7e4]\nomegas = [0.0]\nzetas = [0.0]"),
                           ("[0, 1]", "residues = [4.7e4, -1.4e4]\nomegas = [0.0, 28.27]\n"
                                      "zetas = [0.0, 0.015]")):  # fmt: skip
        picked, full = _hdd_modes(modes), _hdd_modes(modes, written)
        np.testing.assert_allclose(_case(full).build().P, _case(picked).build().P, rtol=1e-12)


def test_design_model_of_another_form_and_truth_untouched() -> None:
    """A zpk [design_model] for the third-order plant: designed on it, simulated on the truth."""
    text = (EXAMPLES / "third_order.toml").read_text()
    plain = _case(text).build()
    text = _edit(text, "[design]\n", "[design_model]\npoles = [-11.0, [-10.0, 17.0]]\n"
                                     "gain = 1100.0\n\n[design]\n")  # fmt: skip
    model = _case(text).build()
    a = np.poly([-11.0, -10.0 + 17.0j, -10.0 - 17.0j]).real[1:]
    np.testing.assert_allclose(model.theta, theta_true(a, np.array([1100.0])), rtol=1e-9)
    np.testing.assert_array_equal(model.truth.A, plain.truth.A)
    assert not np.allclose(model.theta, plain.theta)


@pytest.mark.parametrize(("old", "new", "expected"), [
    ("modes = [0]", "modes = [0, 5]", "[design_model].modes: index 5 is not a mode"),
    ("modes = [0]", "modes = [1, 1]", "lists a mode twice"),
    ("modes = [0]", "modes = []", "must be a non-empty list of mode indices 0..4"),
    ("modes = [0]", "modes = [0]\ngain = 1.0", "[design_model].gain: does not belong with"),
    ("modes = [0]", "modes = [0]\ndelay = 0.1", "[design_model].delay: unknown key"),
    ("modes = [0]", "poles = [-1.0, -2.0]\nzeros = [-3.0, -4.0]\ngain = 1.0",
     "[design_model]: the design model is biproper"),
])  # fmt: skip
def test_design_model_rules(old: str, new: str, expected: str) -> None:
    with pytest.raises(CaseError) as err:
        _case(_edit(HDD, old, new)).build()
    assert expected in str(err.value)


def test_modes_need_a_modal_plant() -> None:
    text = _edit((EXAMPLES / "third_order.toml").read_text(), "[design]\n",
                 "[design_model]\nmodes = [0]\n\n[design]\n")  # fmt: skip
    with pytest.raises(CaseError, match=r"\[design_model\]\.modes: takes modes of a modal"):
        _case(text)


# -- units ---------------------------------------------------------------------------------------


def test_defined_unit_is_an_exact_scale() -> None:
    """The HDD case in tracks equals the same case written in um (every length x 0.254) with
    internal tracks: the same internal model, the same P."""
    tracks = load(EXAMPLES / "hdd_servo.toml").build()
    um = _edit(HDD, 'output = "track"', 'output = "um"\ninternal_output = "track"')
    um = _edit(um, "residues = [4.7e4, -1.4e4, 2.4e3, -3.0e3, 1.2e3]",
               "residues = [11938.0, -3556.0, 609.6, -762.0, 304.8]")  # fmt: skip
    um = _edit(um, "height = 1.0", "height = 0.254")
    model = _case(um).build()
    assert model.units.output_factor == pytest.approx(1 / 0.254, rel=1e-15)
    np.testing.assert_allclose(model.P, tracks.P, rtol=1e-12)
    np.testing.assert_allclose(model.reference().height, 1.0, rtol=1e-15)


def test_defined_unit_any_factor_and_internal() -> None:
    """A defined unit can be internal too, with any factor: 'deg' written as a defined
    'mydeg' = "0.0174532925199 rad" gives the motor's factors of deg to 1e-12."""
    text = (EXAMPLES / "dc_motor.toml").read_text()
    shipped = _case(text).build()
    text = _edit(text, 'internal_output = "deg"', 'internal_output = "mydeg"\n\n[units.define]\n'
                 f'mydeg = "{math.pi / 180:.15g} rad"')  # fmt: skip
    model = _case(text).build()
    assert model.units.output_factor == pytest.approx(shipped.units.output_factor, rel=1e-12)
    np.testing.assert_allclose(model.P, shipped.P, rtol=1e-12)


@pytest.mark.parametrize(("define", "expected"), [
    ('track = "0.254"', 'must be "<number > 0> <known unit>"'),
    ('track = "-1 um"', 'must be "<number > 0> <known unit>"'),
    ('track = "1 furlong"', 'must be "<number > 0> <known unit>"'),
    ('um = "1 um"', "[units].define.um: a new unit's name must be an identifier that is not"),
    ("track = 0.254", 'must be "<number > 0> <known unit>"'),
])  # fmt: skip
def test_define_rules(define: str, expected: str) -> None:
    with pytest.raises(CaseError) as err:
        _case(_edit(HDD, 'track = "0.254 um"', define))
    assert expected in str(err.value)


# -- the box floor -------------------------------------------------------------------------------


def test_box_floor_at_an_integrator() -> None:
    """The motor's a_0 = 0 gets [-floor, floor]; the other entries stay relative."""
    model = load(EXAMPLES / "dc_motor.toml").build()
    sl = model.shape.param_slices
    lo, hi = model.P[sl["theta_min"]], model.P[sl["theta_max"]]
    th = model.theta
    np.testing.assert_allclose([lo[1], hi[1]], [-0.002, 0.002])
    np.testing.assert_allclose(lo[[0, 2]], th[[0, 2]] - 0.1 * abs(th[[0, 2]]), rtol=1e-15)
    np.testing.assert_allclose(hi[[0, 2]], th[[0, 2]] + 0.1 * abs(th[[0, 2]]), rtol=1e-15)


def test_box_without_floor_at_an_integrator_names_the_fix() -> None:
    text = _edit((EXAMPLES / "dc_motor.toml").read_text(), "floor = 0.002\n", "")
    with pytest.raises(CaseError, match=r"relative box is empty there; give \[box\]\.floor"):
        _case(text).build()


def test_floor_only_with_relative() -> None:
    text = _edit(HDD, "relative = 0.02\nfloor = 0.01", "floor = 0.01\ntheta_min = [0.0]\n"
                                                    "theta_max = [1.0]")  # fmt: skip
    with pytest.raises(CaseError, match=r"\[box\]\.floor: only belongs with relative"):
        _case(text)


# -- the delay in a case -------------------------------------------------------------------------


def test_case_delay_in_internal_units_and_applied() -> None:
    """[plant].delay is in file time units (7.5 us written in ms), and the case's run applies it:
    the same case without it measures differently."""
    short = _edit(HDD, "horizon = 40.0", "horizon = 4.5")  # before the slow growth shows
    model = _case(short).build()
    assert model.delay == pytest.approx(0.0075)
    undelayed = _case(_edit(short, "delay = 0.0075\n", "")).build()
    assert undelayed.delay == 0.0
    delayed, plain = run(model), run(undelayed)
    assert delayed.stable and plain.stable
    assert np.max(np.abs(delayed.y - plain.y)) > 1e-4


def test_case_delay_continuous_uses_pade() -> None:
    """Continuous mode: the delayed plant is the truth behind the order-pade_order Pade
    approximant (its states appended), and a step too long for it is a clear error."""
    text = _edit(HDD, "ts = 0.03\n", 'ts = 0.03\nmode = "continuous"\npade_order = 2\n')
    res = run(_case(text).build())
    assert res.mode == "continuous" and res.xp_final.size == 10 + 2
    text = _edit(text, "dt = 0.003", "dt = 0.03")
    with pytest.raises(Exception, match="RK4 needs dt <="):
        run(_case(text).build())


def test_negative_delay_rejected() -> None:
    with pytest.raises(CaseError, match=r"\[plant\]\.delay: must be >= 0"):
        _case(_edit(HDD, "delay = 0.0075", "delay = -0.001"))


def test_the_hdd_10_track_seek_is_settled_faster_by_gains_tuned_for_it() -> None:
    """hdd_seek10.toml's gains (tuned for 10 tracks in 3 ms) settle that seek to +-0.1 track
    sooner than hdd_servo.toml's 1-track gains, whose slow real pole a 1 % band shows, and the
    loop passes the screen."""
    from darcgen.cases.tune import measures, screen
    from darcgen.pipeline import build_controller

    tuned = load(EXAMPLES / "hdd_seek10.toml").build()
    assert tuned.reference().height == pytest.approx(10.0)
    text = (EXAMPLES / "hdd_seek10.toml").read_text().split("# written by darcgen tune")[0]
    borrowed = _case(text).build()  # the same seek with hdd_servo.toml's [gains]
    assert dict(borrowed.case.gains)["f"] == dict(load(EXAMPLES / "hdd_servo.toml").gains)["f"]
    ctl = build_controller(tuned.shape, tuned.case.name)
    assert screen(tuned, ctl, tuned.P) < 0.0
    fast, slow = (measures(m, run(m, m.truth, ctl))["settling"] for m in (tuned, borrowed))
    assert fast is not None and slow is not None and fast < 0.6 * slow

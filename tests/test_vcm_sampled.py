"""The VCM study's sampled-data rows: results.json's ``sampled_runs`` and
``monte_carlo_sampled``, the error between the samples, the computation-delay row, and the case
format's ``[simulation].compute_delay``."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.signal

from darcgen.build.compiler import find_compiler
from darcgen.cases import parse
from darcgen.cases import runs as case_runs
from darcgen.cases.linearized import instability
from darcgen.cases.runs import metrics, run
from darcgen.exceptions import CaseError, ParameterError
from darcgen.pipeline import build_controller
from darcgen.plant import scale_input
from darcgen.simulation import simulate
from darcgen.study import report, vcm
from darcgen.study.intersample import intersample_error

METRICS = ("e_M_um", "L2_e_um", "L2_u_V")
EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "cases"


@pytest.fixture(scope="module")
def study() -> vcm.Study:
    return vcm.Study.default()


@pytest.fixture(scope="module")
def model():
    return vcm.sampled_model()


@pytest.fixture(scope="module")
def rows(study) -> list[dict]:
    return vcm.sampled_runs(study)


def _nominal(rows, float_build=False, multirate=None):
    """The 25 us row without delay, at the case's input rate unless ``multirate`` is given."""
    multirate = multirate or vcm.sampled_model().simulation().multirate
    return next(r for r in rows if math.isclose(r["ts_s"], 25e-6) and r["compute_delay_s"] == 0
                and r["multirate"] == multirate and r["float"] is float_build)  # fmt: skip


def test_sampled_runs_carry_every_setting_with_typed_fields(rows):
    builds = (False, True) if find_compiler() is not None else (False,)
    settings = {(round(r["ts_s"] * 1e8), round(r["compute_delay_s"] * 1e8), r["multirate"],
                 r["float"]) for r in rows}  # fmt: skip
    own = vcm.sampled_model().simulation().multirate
    assert settings == {(round(ts * 1e5), round(delay * 1e5), m or own, f)
                        for ts, delay, m in vcm.SAMPLED_SETTINGS for f in builds}  # fmt: skip
    assert len(rows) == len(settings)
    for r in rows:
        assert r["gains"] == "sampled-tuned" and r["plant"] == "full" and r["k"] == 1
        assert r["case"] == "vcm_identified.toml" and r["shape"] == [4, 2, 1]
        assert r["internal_units"] == {"time": "ms", "output": "um", "input": "mV12",
                                       "input_V": pytest.approx(0.0115, rel=1e-12)}
        assert len(r["P"]) == vcm.sampled_model().shape.np
        assert r["step_method"] == "rk4" and isinstance(r["float"], bool)
        assert isinstance(r["stable"], bool) and isinstance(r["verdict"], str)
        for key in (*METRICS, "intersample_e_max"):
            # a run that is not stable is reported by its verdict, not by numbers
            assert isinstance(r[key], float) if r["stable"] else r[key] is None, key
    nominal = _nominal(rows)
    assert nominal["stable"] and nominal["e_M_um"] > 0


@pytest.mark.skipif(find_compiler() is None, reason="the float build needs a C compiler")
def test_float_row_gives_its_difference_from_the_double_row(rows):
    single, double = _nominal(rows, True), _nominal(rows, False)
    for key in METRICS:
        pct = 100 * (single[key] - double[key]) / double[key]
        assert single["float_vs_double_pct"][key] == pytest.approx(pct, rel=1e-12)
        assert abs(pct) < 1.0, key  # the bound for the firmware build
    assert "float_vs_double_pct" not in double


def test_intersample_maximum_bounds_the_sampled_one(rows):
    """To 1e-9: the between-samples response is the plant's exact ZOH on a grid 10 times finer,
    whose 16,000 steps of a 20 ms run at two inputs per sample round differently from the
    run's own (measured 7e-11). Every stable row has one."""
    stable = [r for r in rows if r["stable"]]
    assert stable and all(isinstance(r["intersample_e_max"], float) for r in stable)
    for r in stable:
        assert r["intersample_e_max"] >= r["e_M_um"] * (1 - 1e-9)


def _case(study, delay=0.0):
    return vcm.sampled_case(study, study.full, delay=delay)


@pytest.mark.parametrize("delay", [0.0, 0.005])
def test_one_point_per_sample_is_the_loops_own_error(study, model, delay):
    case = _case(study, delay)
    sc = study.scenario
    plant = scale_input(study.full, model.units.input_factor)  # the case's input unit
    time, e = intersample_error(plant, case.result.u, case.dt, 1, reference=sc.reference(1),
                                output_disturbance=sc.runout, delay=delay)  # fmt: skip
    np.testing.assert_allclose(time, case.result.time, rtol=1e-12)
    scale = np.max(np.abs(case.result.e))
    np.testing.assert_allclose(e, case.result.e, rtol=0, atol=1e-9 * scale)


# -- the study runs the sampled case's own design -------------------------------------------------


def test_study_plant_in_case_units_is_the_case_truth(study, model):
    """The direction of the input scaling: the study's 12th-order model (ms/um/V) with its input
    in 11.5 mV units is the case's truth plant, which the case builds from the file."""
    scaled = scale_input(study.full, model.units.input_factor)
    for name in "ABCD":
        ours, theirs = (np.asarray(getattr(m, name), dtype=float) for m in (scaled, model.truth))
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12 * np.max(np.abs(theirs)))
    assert model.units.input_factor == pytest.approx(1.0 / 0.0115, rel=1e-12)


def test_study_path_equals_the_case_path(study, model):
    """The study's sampled run on its 12th-order model is the case's own run, to 1e-12, and the
    record's metrics are the case's, converted to V."""
    case = vcm.sampled_case(study, study.full)
    direct = run(model)
    for name in ("y", "u", "e"):
        ours, theirs = getattr(case.result, name), getattr(direct, name)
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12 * np.max(np.abs(theirs)))
    np.testing.assert_array_equal(case.P, model.P)
    np.testing.assert_array_equal(case.x0, model.x0())
    theirs = metrics(model, direct)  # file units: um, V
    assert case.metrics.e_M_um == pytest.approx(theirs["e_M"], rel=1e-12)
    assert case.metrics.L2_u_V == pytest.approx(theirs["L2_u"], rel=1e-12)
    assert case.metrics.u_max_V == pytest.approx(theirs["u_max"], rel=1e-12)


def test_sampled_design_summary_names_the_dropped_zero(study):
    summary = vcm._sampled_summary(study)
    (dropped,) = summary["dropped_zeros_rad_per_s"]
    assert dropped[1] == 0.0 and dropped[0] == pytest.approx(-34.8e3, rel=0.01)
    kept = summary["design_zeros_rad_per_s"]
    assert len(kept) + 1 == len(study.design.poles_zeros()[1]) == 3
    assert all(abs(complex(*z)) < summary["fastest_zero_rad_per_s"] for z in kept)
    assert summary["shape"] == [4, 2, 1]


def test_sampled_case_refuses_another_scenario(study):
    other = dataclasses.replace(study, ts=0.05)
    with pytest.raises(CaseError, match=r"\[simulation\]: must run at the study's Ts"):
        vcm.sampled_case(other, study.full)


def _brute_force(plant, u, ts, points, delay_steps, w, yr):
    """lsim (scipy's own ZOH, no darcgen code) at Ts / points with the input shifted by
    ``delay_steps`` fine steps; the output as read just before each switch."""
    a, b, c, d = (np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C, plant.D))
    fine = np.repeat(u[:-1], points)
    seen = np.concatenate([np.zeros(delay_steps), fine])[: fine.size]
    h = ts / points
    t = np.arange(fine.size + 1) * h
    drive = np.concatenate([seen, [0.0]])
    sys = scipy.signal.StateSpace(a, b, c, d)
    _, _, x = scipy.signal.lsim(sys, drive, t, interp=False)
    before = np.concatenate([[0.0], drive[:-1]])  # the input held just before each instant
    y = x @ c[0] + d[0, 0] * before
    return t, y + w(t) - yr(t)


@pytest.mark.parametrize("delay_steps", [0, 3, 13])
def test_intersample_error_equals_a_brute_force_fine_grid(delay_steps):
    plant = control.ss(control.tf([0.5, 1.0, 40.0], [1.0, 0.4, 25.0]))  # biproper, resonant
    rng = np.random.default_rng(3)
    ts, points = 0.1, 10
    u = rng.normal(size=40)
    delay = delay_steps * ts / points
    w = lambda t: 0.1 * np.sin(3.0 * t)  # noqa: E731
    yr = lambda t: 0.2 * t  # noqa: E731
    time, e = intersample_error(plant, u, ts, points, reference=lambda t: yr(t)[None],
                                output_disturbance=w, delay=delay)  # fmt: skip
    t_ref, e_ref = _brute_force(plant, u, ts, points, delay_steps, w, yr)
    np.testing.assert_allclose(time, t_ref, rtol=1e-12)
    np.testing.assert_allclose(e, e_ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(e_ref)))


def test_intersample_error_refuses_bad_points():
    plant = control.ss(control.tf([1.0], [1.0, 1.0]))
    for points in (0, 1.5, True):
        with pytest.raises(ParameterError, match="points per sample"):
            intersample_error(plant, [1.0, 2.0], 0.1, points, reference=lambda t: t[None])


def test_compute_delay_row_is_the_run_with_that_input_delay(study, model, rows):
    ts, delay, _ = next(s for s in vcm.SAMPLED_SETTINGS if s[1] > 0)
    row = next(r for r in rows if r["compute_delay_s"] > 0 and not r["float"])
    assert row["compute_delay_s"] == pytest.approx(delay * 1e-3, rel=1e-12)
    sc, sim = study.scenario, model.simulation()
    direct = simulate(scale_input(study.full, model.units.input_factor),
                      case_runs.controller(model), model.P, sc.horizon, ts, mode="sampled",
                      reference=sc.reference(model.shape.nyr), output_disturbance=sc.runout,
                      x0=model.x0(), delay=delay, multirate=sim.multirate,
                      identifier=case_runs.identifier_run(model))  # fmt: skip
    case = _case(study, delay)
    np.testing.assert_allclose(case.result.y, direct.y, rtol=1e-12,
                               atol=1e-12 * np.max(np.abs(direct.y)))
    assert (row["stable"], row["verdict"]) == (direct.stable, direct.verdict)
    undelayed = _case(study)
    n = min(undelayed.result.y.size, direct.y.size)
    assert not np.allclose(undelayed.result.y[:n], direct.y[:n])  # the delay reached the plant


def test_single_rate_row_is_the_case_run_with_one_input_per_sample(study, model, rows):
    """The row with one input per sample is the case's run with [simulation].multirate = 1:
    the same y to 1e-12, recorded every Ts; the gains were tuned for two updates per sample,
    and with one the loop is lost (method.md §23), so the row says so by its verdict."""
    row = _nominal(rows, multirate=1)
    direct = run(model.with_simulation(multirate=1))
    case = vcm.sampled_case(study, study.full, multirate=1)
    n = min(case.result.y.size, direct.y.size)
    np.testing.assert_allclose(case.result.y[:n], direct.y[:n], rtol=1e-12,
                               atol=1e-12 * np.max(np.abs(direct.y[:n])))  # fmt: skip
    assert case.dt == pytest.approx(study.ts) and direct.dt == pytest.approx(study.ts)
    assert row["ts_s"] == pytest.approx(25e-6, rel=1e-12) and row["dt"] == case.dt
    assert (row["stable"], row["verdict"]) == (direct.stable, direct.verdict)
    assert not row["stable"] and _nominal(rows)["stable"]


def test_sampled_monte_carlo_entry(study):
    mc = vcm._sampled_monte_carlo(study, 2, 1, vcm.DEFAULT_SEED, False)
    assert mc["samples"] == 4 and isinstance(mc["unstable"], int)
    assert mc["unstable"] == 0  # the sampled design holds these plants (nominal: every one)
    assert mc["shape"] == [4, 2, 1] and mc["case"] == "vcm_identified.toml"
    assert set(mc["worst"]) == set(mc["typical"]) == set(METRICS)
    assert set(mc["by_family"]) == {"reduced", "full"}
    assert mc["float"] is (find_compiler() is not None)
    assert mc["ts_s"] == pytest.approx(25e-6) and mc["step_method"] == "rk4"
    assert mc["multirate"] == vcm.sampled_model().simulation().multirate
    for key in METRICS:  # the worst is the largest run: at least the 90th percentile, the median
        assert mc["worst"][key] >= mc["p90"][key] >= mc["typical"][key]
    model = vcm.sampled_model()
    ctl = build_controller(model.shape, model.case.name)
    assert mc["linearized_unstable"] == sum(
        instability(model, ctl, model.P, vcm._in_case_units(
            model, study.plant(family, i, vcm.DEFAULT_SEED))) >= 0.0
        for family in ("reduced", "full") for i in range(2))  # fmt: skip
    # the same plants run one by one, through the study's generator
    for family in ("reduced", "full"):
        cases = [vcm.sampled_case(study, study.plant(family, i, vcm.DEFAULT_SEED), family,
                                  float_build=mc["float"]) for i in range(2)]  # fmt: skip
        worst = max(range(2), key=lambda i: cases[i].metrics.e_M_um)
        entry = mc["by_family"][family]
        assert entry["worst"]["e_M_um"] == pytest.approx(cases[worst].metrics.e_M_um, rel=1e-12)
        assert entry["worst_at"]["e_M_um"] == [family, worst]
    print("sampled Monte Carlo, 2 + 2 plants: worst", mc["worst"], "typical", mc["typical"])


def test_sampled_monte_carlo_does_not_depend_on_the_worker_count(study):
    serial = vcm._sampled_monte_carlo(study, 2, 1, vcm.DEFAULT_SEED, False)
    parallel = vcm._sampled_monte_carlo(study, 2, 2, vcm.DEFAULT_SEED, False)
    assert serial == parallel


def test_report_states_which_targets_are_met():
    paper = {"set1": {"e_M_um": 2.41, "L2_e_um": 1.82}, "worst": {"e_M_um": 3.12, "L2_e_um": 2.32}}
    row = {"gains": "sampled-tuned", "plant": "full", "ts_s": 25e-6, "multirate": 1,
           "compute_delay_s": 0.0, "float": True, "e_M_um": 5.5, "L2_e_um": 1.5}  # fmt: skip
    mc = {"ts_s": 25e-6, "multirate": 1, "float": True, "samples": 800, "unstable": 0,
          "linearized_unstable": 0, "worst": {"e_M_um": None, "L2_e_um": 2.0}}  # fmt: skip
    rows = report._sampled_targets({"paper_results": paper, "sampled_runs": [row],
                                    "monte_carlo_sampled": mc})  # fmt: skip
    verdicts = [r[-1] for r in rows]
    assert verdicts[0].startswith("not met: 3.090 um above (2.28 x")
    assert verdicts[1].startswith("met (0.320 um below")
    assert verdicts[2] == "not met: the run is not stable"
    assert verdicts[3].startswith("met")
    assert verdicts[4] == verdicts[5] == "met"  # no plant lost, no linearized loop unstable
    mc["unstable"], mc["linearized_unstable"] = 17, 198
    rows = report._sampled_targets({"paper_results": paper, "sampled_runs": [row],
                                    "monte_carlo_sampled": mc})  # fmt: skip
    assert rows[4][1:] == [0, 17, "not met: 17 of 800 plants lost"]
    assert rows[5][1:3] == [0, 198] and rows[5][3].startswith("not met: 198 of 800 loops grow")


# -- [simulation].compute_delay ------------------------------------------------------------------

HDD = EXAMPLES / "hdd_servo.toml"


def _hdd(*edits: tuple[str, str]):
    """hdd_servo.toml edited, on a 4.5 ms horizon: these tests compare runs, which the seek
    and its settling decide."""
    text = HDD.read_text().replace("horizon = 40.0", "horizon = 4.5")
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    return parse(text, "t.toml", stem="t", directory=EXAMPLES)


def test_compute_delay_adds_to_the_plant_delay():
    """A computation lag c is the input delay c: [plant].delay = 0 with compute_delay = 7.5 us
    runs exactly as [plant].delay = 7.5 us, and the two add."""
    as_plant = _hdd().build()
    compute = _hdd(("delay = 0.0075\n", ""),
                   ("[simulation]\n", "[simulation]\ncompute_delay = 0.0075\n")).build()
    assert compute.delay == 0.0
    assert compute.simulation().compute_delay == pytest.approx(as_plant.delay, rel=1e-12)
    np.testing.assert_array_equal(run(compute).y, run(as_plant).y)
    both = _hdd(("[simulation]\n", "[simulation]\ncompute_delay = 0.01\n")).build()
    total = _hdd(("delay = 0.0075", "delay = 0.0175")).build()
    np.testing.assert_allclose(run(both).y, run(total).y, rtol=1e-12, atol=1e-12)
    assert not np.allclose(run(both).y, run(as_plant).y)


def test_negative_compute_delay_is_refused():
    with pytest.raises(CaseError, match=r"\[simulation\]\.compute_delay: must be >= 0"):
        _hdd(("[simulation]\n", "[simulation]\ncompute_delay = -1e-3\n"))

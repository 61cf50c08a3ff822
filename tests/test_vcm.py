"""The VCM study (darcgen.study): scenario, metrics, plant families, runs, Monte Carlo, report."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

import control
import numpy as np
import pytest

from darcgen.analysis.families import box_member, perturb_full, scale_modes, theta_box
from darcgen.analysis.metrics import tracking_metrics
from darcgen.analysis.references import RestToRest
from darcgen.build.compiler import find_compiler
from darcgen.cases import CASES_DIR
from darcgen.cli import vcm as vcm_command
from darcgen.exceptions import ParameterError
from darcgen.study import report as report_module
from darcgen.study import vcm
from darcgen.study.gains import gain_sets
from darcgen.study.paper import paper_data
from darcgen.study.plants import input_floor

SCENARIO = vcm.Study.default().scenario
PAPER = paper_data()["paper_results"]


@pytest.fixture(scope="module")
def study() -> vcm.Study:
    return vcm.Study.default()


# -- scenario and metrics -------------------------------------------------------------------------


def test_scenario_is_the_case_in_ms_and_um():
    assert SCENARIO.y_f == pytest.approx(648 * 3.945)
    assert (SCENARIO.t_f, SCENARIO.horizon, SCENARIO.runout.t_on) == (5.0, 20.0, 10.0)
    # 110 pi rad/s is 0.11 pi rad/ms
    assert SCENARIO.runout.cos_terms[0][1] == pytest.approx(0.11 * math.pi)


@pytest.mark.parametrize("q", [3, 4, 5])
def test_reference_derivatives_agree_with_finite_differences(q):
    profile = RestToRest(SCENARIO.y_f, SCENARIO.t_f, q)
    t = np.linspace(0.05, 4.95, 50)
    h = 1e-5
    d = profile.derivatives(t, q)
    ahead, behind = profile.derivatives(t + h, q), profile.derivatives(t - h, q)
    for j in range(q):
        fd = (ahead[j] - behind[j]) / (2 * h)
        assert np.allclose(fd, d[j + 1], rtol=1e-6, atol=1e-6 * np.max(np.abs(d[j + 1])))


@pytest.mark.parametrize("q", [3, 4])
def test_reference_is_rest_to_rest_and_smooth_below_order_q(q):
    profile = RestToRest(SCENARIO.y_f, SCENARIO.t_f, q)
    eps = 1e-9
    for t_end in (0.0, SCENARIO.t_f):
        d = profile.derivatives([t_end - eps, t_end + eps], q)
        assert np.allclose(d[:q, 0], d[:q, 1], atol=1e-4), t_end
    assert profile.derivatives([0.0, SCENARIO.t_f, 30.0], 0)[0].tolist() == pytest.approx(
        [0.0, SCENARIO.y_f, SCENARIO.y_f]
    )
    # the q-th derivative jumps at the start (the quintic's jerk, the septic's snap)
    assert abs(profile.derivatives([eps], q)[q, 0]) > 1.0


def test_quintic_is_smart_and_laws_beyond_its_order_are_refused():
    assert RestToRest(1.0, 1.0, 3).poly.coef.tolist() == pytest.approx([0, 0, 0, 10, -15, 6])
    quintic = dataclasses.replace(SCENARIO, profile_order=3)
    quintic.reference(4)  # N = 3 needs y_r''': bounded
    with pytest.raises(ParameterError, match="impulses"):
        quintic.reference(5)  # N = 4 needs y_r'''': impulses


def test_metrics_of_known_signals():
    t = np.linspace(0.0, 20.0, 20001)
    band = 0.1 * SCENARIO.track_um
    e = np.where(t < 7.0, 2.0 * band, 0.5 * band) * np.cos(2 * np.pi * t)  # settles at t = 7
    u = 3.0 + np.zeros_like(t)
    m = tracking_metrics(t, e, u, SCENARIO)
    assert m.e_M_um == pytest.approx(2.0 * band)
    rms = math.sqrt((7.0 * (2 * band) ** 2 + 13.0 * (0.5 * band) ** 2) / 20.0 / 2.0)
    assert m.L2_e_um == pytest.approx(rms, rel=1e-3)
    assert (m.L2_u_V, m.u_max_V, m.chattering) == pytest.approx((3.0, 3.0, 0.0))
    assert m.e_F_um == pytest.approx(0.5 * band)
    assert m.settling_time_s == pytest.approx(2.0e-3, abs=2e-6)  # 7 ms - t_f = 5 ms
    w = SCENARIO.runout(t)
    assert tracking_metrics(t, w, u, SCENARIO).runout_attenuation == pytest.approx(1.0)
    never = tracking_metrics(t, np.full_like(t, 2 * band), u, SCENARIO)
    assert never.settling_time_s is None
    square = tracking_metrics(t, e, np.where(np.arange(t.size) % 2, 1.0, -1.0), SCENARIO)
    assert square.chattering == pytest.approx(2.0, rel=1e-3)  # |delta u| = 2 |u|


def test_metrics_reject_mismatched_signals():
    with pytest.raises(ParameterError, match="equally long"):
        tracking_metrics([0.0, 1.0], [0.0], [0.0, 1.0], SCENARIO)


# -- plants ---------------------------------------------------------------------------------------


def test_unperturbed_modal_model_is_the_full_model(study):
    same = perturb_full(study.full, 0.0, np.random.default_rng(0))
    for w in (0.3, 1.3, 18.6, 67.0):
        assert complex(same(1j * w)) == pytest.approx(complex(study.full(1j * w)), rel=1e-9)
    # modal constants fixed: a 10 % lower first resonance raises the static gain ~11 %
    lower = scale_modes(study.full, [0.9, 1, 1, 1, 1, 1], 1.0)
    assert 1.08 < control.dcgain(lower) / control.dcgain(study.full) < 1.14


def test_reduced_family_stays_in_the_box(study):
    rng = np.random.default_rng(1)
    lo, hi = (study.design.theta - study.box * abs(study.design.theta),
              study.design.theta + study.box * abs(study.design.theta))  # fmt: skip
    for _ in range(5):
        theta = vcm._plant_theta(box_member(*theta_box(study.design.theta, study.box), 4, 3, rng))
        assert np.all((lo <= theta) & (theta <= hi))


def test_input_floor_rules_out_the_papers_voltage_on_the_full_model(study):
    sc = study.scenario
    full = input_floor(study.full, sc.reference(1), sc.horizon, PAPER["set1"]["L2_e_um"])
    reduced = input_floor(study.design.sys, sc.reference(1), sc.horizon, PAPER["set1"]["L2_e_um"])
    hold = math.sqrt((sc.horizon - sc.t_f) / sc.horizon) * sc.y_f / control.dcgain(study.full)
    assert hold < full  # holding y_f after the seek alone costs this much
    assert reduced < PAPER["set1"]["L2_u_V"] < full


# -- gains and runs -------------------------------------------------------------------------------


def test_gains_check_their_sizes(study):
    with pytest.raises(ParameterError, match="f: must have N = 2 entries, got 1"):
        gain_sets()["continuous"][0].parameters(study.shape(1), study.design.theta, study.box)


def test_first_order_darc_meets_the_papers_set1_on_both_plants(study):
    for label, plant in (("reduced", study.plant("reduced", vcm.SET1, vcm.DEFAULT_SEED)),
                         ("full", study.full)):  # fmt: skip
        case = vcm.simulate_case(study, 1, plant, label=label)
        assert case.result.stable, label
        m = case.metrics
        # reached: ~1.1 um and ~0.35 um; the paper's Set 1: 2.41 um and 1.82 um
        assert m.e_M_um < 1.5 and m.L2_e_um < 0.6, (label, m)
        assert m.e_M_um < PAPER["set1"]["e_M_um"] and m.L2_e_um < PAPER["set1"]["L2_e_um"]


def test_unstable_configuration_is_reported_not_raised(study):
    wild = gain_sets()["continuous"][1].with_(observer_poles=(-40.0, -45.0, -50.0, -55.0),
                                              f=(50.0, 50.0))
    case = vcm.simulate_case(study, 1, study.full, gains=wild)
    assert not case.result.stable and case.metrics is None
    record = case.record(study.scenario)
    assert record["stable"] is False and record["e_M_um"] is None
    assert 0.0 < record["diverged_at_s"] < 0.020
    bad = dataclasses.replace(study, gains={1: wild})
    mc = vcm.monte_carlo(bad, 2, workers=1, ks=(1,), progress=False)
    full = mc["controllers"][vcm.CONTROLLERS[1]]["by_family"]["full"]
    assert full["unstable"] == 2 and full["worst"]["e_M_um"] is None


def test_monte_carlo_does_not_depend_on_the_worker_count(study):
    serial = vcm.monte_carlo(study, 3, workers=1, ks=(0, 1), progress=False)
    parallel = vcm.monte_carlo(study, 3, workers=2, ks=(0, 1), progress=False)
    assert serial == parallel


def test_results_json_schema_and_report(tmp_path, capsys):
    args = argparse.ArgumentParser()
    vcm_command.configure(args)
    options = args.parse_args(["--out", str(tmp_path), "--samples", "2", "--workers", "1"])
    assert vcm_command.run(options) == 0
    assert "D-ARC k=1" in capsys.readouterr().out
    results = json.loads((tmp_path / "results.json").read_text())
    assert len(results["hankel_singular_values"]) == 12
    red = results["reduced"]
    assert len(red["poles"]) == 4 and len(red["zeros"]) == 3
    assert red["hankel_error"] == pytest.approx(red["sigma_5"], rel=1e-6)
    keys = {"controller", "k", "plant", "stable", "e_M_um", "L2_e_um", "L2_u_V", "e_F_um",
            "time_unit_s", "dt", "P", "x0"}  # fmt: skip
    assert len(results["runs"]) == 2 * len(vcm.CONTROLLERS)
    for run in results["runs"]:
        assert keys <= set(run) and run["plant"] in ("full", "reduced")
        shape = vcm.Study.default().shape(run["k"])
        assert len(run["P"]) == shape.np and len(run["x0"]) == shape.nx
    mc = results["monte_carlo"]
    assert mc["samples"] == 4
    for name in ("typical", "p90", "worst"):
        assert set(mc[name]) == {"e_M_um", "L2_e_um", "L2_u_V"}
    assert set(results["certificates"]) == set(vcm.CONTROLLERS.values())
    lemma1 = {
        name: c["Lemma-1 condition"]["certified"] for name, c in results["certificates"].items()
    }
    assert lemma1["ARC"] and lemma1["D-ARC k=1"]  # the defaults that meet every certificate
    assert all(r["stable"] for r in results["runs"])
    tuned = {r["float"]: r for r in results["sampled_runs"]
             if r["gains"] == "sampled-tuned" and r["plant"] == "full"
             and math.isclose(r["ts_s"], 25e-6) and r["compute_delay_s"] == 0.0
             and r["multirate"] == results["monte_carlo_sampled"]["multirate"]}  # fmt: skip
    if find_compiler() is not None:  # the firmware's float build: within 1 % of double
        single, double = tuned[True], tuned[False]
        for key in ("e_M_um", "L2_e_um", "L2_u_V"):
            assert single[key] == pytest.approx(double[key], rel=0.01), key
    base = results["baseline"]  # the classical row, on the same plants as the sampled D-ARC
    assert base["stable"] and base["feedforward"] and base["monte_carlo"]["samples"] == 4
    assert base["monte_carlo"]["samples"] == results["monte_carlo_sampled"]["samples"]
    later = results["monte_carlo_sampled"]["seeks"]  # the same plants, estimates kept
    assert [s["seek"] for s in later] == list(range(2, vcm.SEEKS + 1))
    assert all(s["samples"] == base["monte_carlo"]["samples"] for s in later)
    report = (tmp_path / "report.md").read_text()
    assert "## The classical baseline (sampled, same scenario and plants)" in report
    assert "`darcgen/cases/vcm_identified.toml`" in report and "shape (4, 2, 1)" in report
    short = report_module._baseline_section(results)["short"]  # a paragraph of its own says why
    assert ("\n\nWhy the sampled D-ARC falls short where it does" in report) is short
    mc = results["monte_carlo_sampled"]  # the identifier's fits, counted per family
    assert set(mc["identified"]) == {"reduced", "full"}
    said = f"fits used on {mc['identified']['reduced']} of its {mc['samples'] // 2} plants"
    assert (said in report) is short
    spec = vcm.sampled_model().case.identifier
    assert results["sampled_design"]["identifier"]["every"] == spec.every
    assert results["sampled_design"]["shape"] == [4, 2, 1]
    assert {r["shape"][1] for r in results["sampled_runs"] if r["gains"] == "sampled-tuned"} == {2}
    for figure in results["figures"].values():
        assert (tmp_path / figure).stat().st_size > 0 and f"({figure})" in report
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp files left


@pytest.mark.parametrize(("change", "rule"), [
    (("observer_poles = [-5.171, -6.274, -7.378, -8.482]", "k_obs = [1.0, 2.0, 3.0, 4.0]"),
     "[gains].k_obs: the VCM study's gain sets give observer_poles instead of k_obs"),
    (("observer_poles = [-5.171, -6.274, -7.378, -8.482]",
      "observer_poles = [[-5.171, 1.0], -7.378, -8.482]"),
     "[gains].observer_poles: the VCM study's observer poles are real"),
    (("w_scale = 1.0 ", "w = [1, 1, 1, 1, 1, 1, 1, 1] "),
     "[gains].w: the VCM study's gain sets give w_scale instead of w"),
])  # fmt: skip
def test_case_gains_refuses_what_the_study_cannot_use(tmp_path, change, rule):
    from darcgen.exceptions import CaseError
    from darcgen.study.gains import case_gains

    text = (CASES_DIR / "vcm.toml").read_text()
    assert change[0] in text
    (tmp_path / "vcm.toml").write_text(text.replace(change[0], change[1]))
    with pytest.raises(CaseError) as exc:
        case_gains(tmp_path / "vcm.toml")
    assert str(exc.value) == f"vcm.toml: {rule}"


def test_named_gain_sets_are_read_on_first_use():
    from darcgen.study import gains

    assert gains.DEFAULT_GAINS is gains.gain_sets()["continuous"]
    assert gains.ALTERNATIVE_GAINS is gains.gain_sets()["alternative"]
    assert "sampled" not in gains.gain_sets()  # the sampled design is a case of its own
    assert set(gains.ALTERNATIVE_GAINS) == {1, 2, 3}
    with pytest.raises(AttributeError, match="no attribute 'OTHER_GAINS'"):
        gains.OTHER_GAINS  # noqa: B018

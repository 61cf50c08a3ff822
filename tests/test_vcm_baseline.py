"""The VCM study's classical baseline row (results.json's ``baseline``): the stored design run on
the study's scenario and Monte Carlo plants, equal to the case workflow's run of it, and its
section of the report."""

from __future__ import annotations

import math

import numpy as np
import pytest

from darcgen.cases import load
from darcgen.cases.baseline import ClassicalLoop, family_of, stored_design
from darcgen.cases.tune import measures
from darcgen.exceptions import CaseError
from darcgen.study import report, vcm


@pytest.fixture(scope="module")
def study() -> vcm.Study:
    return vcm.Study.default()


@pytest.fixture(scope="module")
def entry(study) -> dict:
    return vcm.classical_baseline(study, 3, vcm.DEFAULT_SEED, workers=1, progress=False)


def test_the_study_row_is_the_case_workflows_run_of_the_stored_design(study, entry) -> None:
    """The study's scenario, truth and Ts are the case's: its nominal numbers equal what
    darcgen baseline's own run of vcm_baseline.toml gives (file units: um, V)."""
    model = load(vcm.BASELINE_CASE).build()
    loop = ClassicalLoop.of(model, family_of(model), stored_design(model))
    mine = measures(model, loop.run())
    assert entry["stable"] and entry["feedforward"]
    for key, theirs in (("e_M_um", "e_M"), ("L2_e_um", "L2_e"), ("L2_u_V", "L2_u")):
        assert entry[key] == pytest.approx(mine[theirs], rel=1e-12), key
    assert entry["spectral_radius"] == pytest.approx(loop.spectral_radius(), rel=1e-12)
    assert entry["spectral_radius"] < 1.0
    assert entry["intersample_e_max"] >= entry["e_M_um"]  # the samples are among the points
    assert list(entry["gains"].values()) == list(model.case.baseline.design)


def test_its_monte_carlo_is_the_study_plants_and_agrees_with_the_spectral_radius(study,
                                                                                 entry) -> None:
    """Both families, ``samples`` each; a plant is unstable exactly when the loop's spectral
    radius on it is >= 1, and the worst e_M is the largest over the stable runs."""
    mc = entry["monte_carlo"]
    assert mc["samples"] == 6 and set(mc["by_family"]) == {"reduced", "full"}
    model = load(vcm.BASELINE_CASE).build()
    loop = ClassicalLoop.of(model, family_of(model), stored_design(model))
    plants = [study.plant(f, i, vcm.DEFAULT_SEED) for f in ("reduced", "full") for i in range(3)]
    radii = [loop.spectral_radius(p) for p in plants]
    assert mc["unstable"] == sum(r >= 1.0 for r in radii)
    assert mc["largest_spectral_radius"] == pytest.approx(max(radii), rel=1e-12)
    e_m = [vcm.tracking_metrics(r.time, r.e, r.u, study.scenario).e_M_um
           for r in map(loop.run, plants) if r.stable]  # fmt: skip
    assert mc["worst"]["e_M_um"] == pytest.approx(max(e_m), rel=1e-12)


def test_the_worker_count_does_not_change_it(study, entry) -> None:
    assert vcm.classical_baseline(study, 3, vcm.DEFAULT_SEED, workers=2,
                                  progress=False) == entry  # fmt: skip


def test_switching_the_feedforward_off_changes_the_row(study, entry, tmp_path) -> None:
    text = vcm.BASELINE_CASE.read_text().replace("feedforward = true", "feedforward = false")
    assert "feedforward = false" in text
    (tmp_path / "vcm_baseline.toml").write_text(
        text.replace('extends = "vcm.toml"', f'extends = "{vcm.BASELINE_CASE.parent}/vcm.toml"'))
    off = vcm.classical_baseline(study, 1, vcm.DEFAULT_SEED, workers=1, progress=False,
                                 case=tmp_path / "vcm_baseline.toml")  # fmt: skip
    assert not off["feedforward"] and off["feedforward_L2_V"] is None
    assert off["spectral_radius"] == entry["spectral_radius"]  # the loop itself is the same
    assert not math.isclose(off["e_M_um"], entry["e_M_um"], rel_tol=1e-3)


def test_a_baseline_at_another_rate_is_refused(study, tmp_path) -> None:
    text = vcm.BASELINE_CASE.read_text()
    assert "ts = 25e-6" in text
    (tmp_path / "vcm_baseline.toml").write_text(
        text.replace("ts = 25e-6", "ts = 50e-6")
        .replace('extends = "vcm.toml"', f'extends = "{vcm.BASELINE_CASE.parent}/vcm.toml"'))
    with pytest.raises(CaseError, match="must run at the study's Ts"):
        vcm.classical_baseline(study, 1, vcm.DEFAULT_SEED, workers=1, progress=False,
                               case=tmp_path / "vcm_baseline.toml")  # fmt: skip


def test_the_report_holds_the_verdict_against_the_sampled_darc(entry) -> None:
    """The verdict rows compare the sampled D-ARC's nominal and Monte Carlo numbers with the
    baseline's, by ratio, and say which way each one goes."""
    mc = {"controller": "D-ARC k=1", "ts_s": 25e-6, "multirate": 1, "float": True, "samples": 6,
          "unstable": 0,
          "worst": {"e_M_um": 2 * entry["monte_carlo"]["worst"]["e_M_um"], "L2_e_um": 1.0,
                    "L2_u_V": 25.0},
          "typical": {"e_M_um": 1.0, "L2_e_um": 1.0, "L2_u_V": 25.0},
          "p90": {"e_M_um": 1.5, "L2_e_um": 1.0, "L2_u_V": 25.0}, "by_family": {}}
    nominal = {"gains": "sampled-tuned", "plant": "full", "ts_s": 25e-6, "multirate": 1,
               "compute_delay_s": 0.0, "float": True, "e_M_um": 0.5 * entry["e_M_um"],
               "L2_e_um": entry["L2_e_um"], "L2_u_V": 25.0, "intersample_e_max": 1.0}  # fmt: skip
    section = report._baseline_section({"baseline": entry, "monte_carlo_sampled": mc,
                                        "sampled_runs": [nominal]})  # fmt: skip
    verdict = {row[0]: row for row in section["verdict"]}
    assert verdict["e_M (um), 12th-order model"][3] == "0.5"
    assert verdict["e_M (um), 12th-order model"][4] == "D-ARC no worse"
    assert verdict["L2[e] (um), 12th-order model"][4] == "D-ARC no worse"  # equal is no worse
    assert verdict["worst e_M (um), Monte Carlo"][4].startswith("D-ARC falls short by")
    assert "(2.00 x)" in verdict["worst e_M (um), Monte Carlo"][4]
    assert verdict["unstable plants, Monte Carlo"][3:] == ["-", "D-ARC no worse"]  # 0 and 0
    assert section["short"]  # the Monte Carlo worst case: the report says why
    # a baseline that loses plants has an unbounded worst case: the D-ARC that keeps them wins
    lost = {**entry, "monte_carlo": {**entry["monte_carlo"], "unstable": 2}}
    section = report._baseline_section({"baseline": lost, "monte_carlo_sampled": mc,
                                        "sampled_runs": [nominal]})  # fmt: skip
    verdict = {row[0]: row for row in section["verdict"]}
    assert verdict["worst e_M (um), Monte Carlo"][4].startswith(
        "D-ARC better: the baseline is unstable on 2 plants, the D-ARC on 0")
    assert verdict["unstable plants, Monte Carlo"][4] == "D-ARC no worse"
    assert not section["short"]  # no worse nominally, better in the Monte Carlo
    assert [row[0] for row in section["rows"]] == ["D-ARC k=1, sampled-tuned", entry["controller"]]
    assert np.isclose(section["rows"][1][2], entry["e_M_um"])


def test_a_slowly_growing_loop_counts_as_unstable(study) -> None:
    """Full-family plant 81 (seed 5) has a spectral radius of about 1.0003 with the stored
    design: the 20 ms run completes, but the row is judged by the exact radius."""
    vcm._load_baseline(str(vcm.BASELINE_CASE), study.box, study.scenario.profile_order)
    (row,) = vcm._baseline_task(("full", (81,), vcm.DEFAULT_SEED))
    loop = vcm._BASELINE["loop"]
    radius = loop.spectral_radius(study.plant("full", 81, vcm.DEFAULT_SEED))
    assert row["spectral_radius"] == pytest.approx(radius, rel=1e-12)
    assert row["stable"] is (radius < 1.0)
    assert "e_M_um" not in row or row["stable"]

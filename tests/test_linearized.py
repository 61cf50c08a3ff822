"""The loop linearized at rest (darcgen.cases.linearized): on the VCM's sampled D-ARC it predicts
the growth a 20 ms run does not show, it is tune's screen over ``[tune].screen`` family
members, and ``darcgen montecarlo`` reports it for every member."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import control
import numpy as np
import pytest
from test_case import case_text

from darcgen.analysis.tune import jacobian
from darcgen.cases import load, parse
from darcgen.cases.linearized import box_ends, instability
from darcgen.cases.runs import montecarlo, run
from darcgen.cases.tune import load_for_tuning, screen, screening_family, tuning_family
from darcgen.cli import main
from darcgen.pipeline import build_controller
from darcgen.simulation.linear import closed_loop_matrix
from darcgen.study.vcm import SINGLE_RATE_CASE

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "cases"

#: vcm_sampled.toml's design with the gains it had when tuned on the nominal plant alone
#: (method.md section 22.4), which lose plants of its family: the linearization's test bed.
NOMINAL_ONLY = """\
[gains]
observer_poles = [-5.93252, -9.49861, -13.0647, -16.6308]
gamma = [4.25203e-09, 9.24296e-08, 1.46864e-08, 3.49379e-08, 1.37788e-08, 9.29551e-10, 6.8185e-08]
w_scale = 0.0
delta = 0.0
f = [33.0791, 2.95934, 2.13123]
g = [0.0, 0.0, 0.0]
kappa = [0.0, 0.0, 0.0]
d = [0.0, 0.0, 0.0]
r = [1.0, 1.0, 1.0]
"""
#: Members of that case's own family (seed 5): 32 and 8 have an unstable linearized loop that
#: the case's 20 ms run calls stable; 5 and 13 a stable one.
UNSTABLE, STABLE = (32, 8), (5, 13)


@pytest.fixture(scope="module")
def nominal_only(tmp_path_factory) -> Path:
    """vcm_sampled.toml with the :data:`NOMINAL_ONLY` gains, as a case file."""
    text = SINGLE_RATE_CASE.read_text()
    base = SINGLE_RATE_CASE.parent / "vcm.toml"
    text = text.replace('extends = "vcm.toml"', f'extends = "{base}"')
    text = re.sub(r"\[gains\]\n.*?\n\n", lambda _: NOMINAL_ONLY + "\n", text, flags=re.S)
    path = tmp_path_factory.mktemp("nominal_only") / "vcm_sampled.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def sampled(nominal_only):
    model = load(nominal_only).build()
    return model, build_controller(model.shape, model.case.name)


def _frozen(model, horizon: float):
    """The case with adaptation off (the linearization's own assumption) over ``horizon`` s."""
    P = model.P.copy()
    P[model.shape.param_slices["gamma"]] = 0.0
    return dataclasses.replace(model.with_simulation(horizon=horizon), P=P)


def test_the_linearized_loop_predicts_the_growth_a_short_run_misses(sampled) -> None:
    """Spectral radius 1 + d per sample is growth ln(1 + d) / Ts: over 100 ms the run's envelope
    grows at that rate (to 1 %), while the 20 ms run's verdict is "stable"."""
    model, ctl = sampled
    ts, long = model.simulation().ts, _frozen(model, 0.1)
    for index in UNSTABLE:
        plant = model.plant_sample(index)
        d = instability(model, ctl, model.P, plant)
        assert d is not None and d > 1e-3
        assert run(model, plant, ctl).verdict == "stable"
        res = run(long, plant, ctl)
        assert res.verdict == "growing"
        assert res.growth_rate == pytest.approx(math.log1p(d) / ts, rel=0.01)
    for index in STABLE:
        plant = model.plant_sample(index)
        d = instability(model, ctl, model.P, plant)
        assert d is not None and d < -1e-3
        assert run(long, plant, ctl).verdict == "stable"


def test_the_multirate_period_predicts_the_growth_of_the_multirate_run(sampled) -> None:
    """With [simulation].multirate = 2 the period is y read once and two steps at Ts / 2: on a
    member whose loop gain is raised by 10 %, its radius 1 + d is the frozen 300 ms run's growth
    ln(1 + d) / Ts (to 1 %), a prediction the single-rate period misses by far."""
    model, ctl = sampled
    twice = model.with_simulation(multirate=2)
    plant, ts = model.plant_sample(UNSTABLE[0]) * 1.1, model.simulation().ts
    d = instability(twice, ctl, model.P, plant)
    assert d is not None and d > 1e-3
    res = run(_frozen(twice, 0.3), plant, ctl)
    assert res.verdict == "growing" and res.dt == pytest.approx(ts / 2)
    assert res.growth_rate == pytest.approx(math.log1p(d) / ts, rel=0.01)
    single = instability(model, ctl, model.P, plant)
    assert abs(math.log1p(single) / math.log1p(d) - 1.0) > 0.5


def test_the_period_sees_the_computation_delay_the_run_sees(sampled) -> None:
    """[simulation].compute_delay is an input delay of the run (added to [plant].delay): the
    linearized period holds it too, the same loop as that delay written as the plant's."""
    model, ctl = sampled
    lag = 0.2 * model.case.simulation.ts  # file units, a fifth of a sample
    computed = model.with_simulation(compute_delay=lag)
    plant = dataclasses.replace(model.case.plant, delay=lag)
    delayed = dataclasses.replace(model, case=dataclasses.replace(model.case, plant=plant))
    d, d_plant = (instability(m, ctl, model.P) for m in (computed, delayed))
    assert d == pytest.approx(d_plant, abs=1e-12)
    assert abs(d - instability(model, ctl, model.P)) > 1e-5


def test_the_continuous_loop_sees_the_delay_behind_the_runs_pade_approximant() -> None:
    """A continuous run puts a delayed plant behind the Pade approximant of
    [simulation].pade_order; its linearized loop is that of the undelayed case on the plant
    with the approximant in series, built here by python-control."""
    model = parse(case_text({"gain = 5.0": "gain = 5.0\ndelay = 0.05"}), "t.toml").build()
    ctl = build_controller(model.shape, model.case.name)
    num, den = control.pade(model.delay, model.simulation().pade_order)
    behind = control.ss(control.series(control.tf(num, den), model.truth))
    plant = dataclasses.replace(model.case.plant, delay=0.0)
    undelayed = dataclasses.replace(model, case=dataclasses.replace(model.case, plant=plant))
    d = instability(model, ctl, model.P)
    assert d == pytest.approx(instability(undelayed, ctl, model.P, behind), rel=1e-6)
    assert abs(d - instability(undelayed, ctl, model.P)) > 1e-3


def _with_b2_adapted(model):
    """vcm_sampled.toml's set with b_2 adapted again (the Gamma entry it had, method.md 22.6)."""
    sl, i_b2 = model.shape.param_slices, model.shape.theta_names().index("b_2")
    P = model.P.copy()
    P[sl["gamma"].start + i_b2] = 1.37246e-08
    return dataclasses.replace(model, P=P), i_b2


def test_the_shipped_set_does_not_adapt_the_estimate_whose_drift_loses_plants() -> None:
    """method.md §22.6: on member 97 of vcm_sampled.toml's family the loop frozen with b_2 at
    the low end of its box is unstable, with b_2 at its centre stable; so the shipped set does
    not adapt b_2, and over 50 ms that member's run holds, where with b_2 adapted (the Gamma
    entry the set had) theta_hat drifts there under the runout and the run diverges."""
    model = load(SINGLE_RATE_CASE).build()
    adapted, i_b2 = _with_b2_adapted(model)
    s, sl = model.shape, model.shape.param_slices
    assert model.P[sl["gamma"]][i_b2] == 0.0
    ctl = build_controller(s, model.case.name)
    plant = model.plant_sample(97)
    low = model.x0()[s.state_slices["theta_hat"]]
    low[i_b2] = model.P[sl["theta_min"]][i_b2]
    assert instability(model, ctl, model.P, plant) < 0.0
    assert instability(model, ctl, model.P, plant, theta_hat=low) > 1e-3
    long = model.with_simulation(horizon=0.05)
    assert run(long, plant, ctl).verdict == "stable"
    assert run(dataclasses.replace(long, P=adapted.P), plant, ctl).verdict == "diverged"


def test_box_ends_is_the_worst_estimate_at_an_end_of_its_box() -> None:
    """box_ends is the largest instability over each adapted entry at theta_min and theta_max
    (the others at the start), named; it finds b_2 low on member 97 with b_2 adapted, nothing
    unstable with the shipped set (b_2 is not an adapted entry then), and None when nothing
    is adapted."""
    model = load(SINGLE_RATE_CASE).build()
    adapted, i_b2 = _with_b2_adapted(model)
    s, sl = model.shape, model.shape.param_slices
    ctl = build_controller(s, model.case.name)
    plant = model.plant_sample(97)
    distance, where = box_ends(adapted, ctl, adapted.P, plant)
    start = model.x0()[s.state_slices["theta_hat"]]
    by_hand = {}
    for j, name in enumerate(s.theta_names()):
        for end, key in (("low", "theta_min"), ("high", "theta_max")):
            theta_hat = start.copy()
            theta_hat[j] = adapted.P[sl[key]][j]
            by_hand[f"{name} {end}"] = instability(adapted, ctl, adapted.P, plant,
                                                   theta_hat=theta_hat)  # fmt: skip
    assert where == "b_2 low" == max(by_hand, key=by_hand.get)
    assert distance == by_hand["b_2 low"] > 1e-3
    shipped = box_ends(model, ctl, model.P, plant)
    assert shipped[0] < 0.0 and not shipped[1].startswith("b_2")
    frozen = model.P.copy()
    frozen[sl["gamma"]] = 0.0
    assert box_ends(model, ctl, frozen, plant) is None


def test_montecarlo_box_ends_counts_the_loops_an_estimate_s_end_loses(tmp_path, capsys) -> None:
    """``darcgen montecarlo --box-ends``: each row's linearized_box is box_ends of its plant,
    and the summary counts the unstable ones by estimate and end."""
    model = load(SINGLE_RATE_CASE).build()
    text = SINGLE_RATE_CASE.read_text().replace(
        'extends = "vcm.toml"', f'extends = "{SINGLE_RATE_CASE.parent / "vcm.toml"}"')
    shipped = "3.48003e-08, 0.0, 9.25888e-10"
    assert shipped in text
    (tmp_path / "adapted.toml").write_text(text.replace(shipped, "3.48003e-08, 1.37246e-08, "
                                                                 "9.25888e-10"))  # fmt: skip
    adapted = load(tmp_path / "adapted.toml").build()  # b_2 adapted: its Gamma entry back
    np.testing.assert_array_equal(adapted.P, _with_b2_adapted(model)[0].P)
    rows, summary, _ = montecarlo(adapted, 4, 1, box=True)
    ctl = build_controller(model.shape, model.case.name)
    for row in rows:
        d, at = box_ends(adapted, ctl, adapted.P, adapted.plant_sample(row["index"]))
        assert row["linearized_box"] == {"distance": d, "at": at}
    unstable = [r for r in rows if r["linearized_box"]["distance"] >= 0.0]
    assert unstable and summary["linearized_box_unstable"] == len(unstable)
    assert summary["linearized_box_at"] == {"b_2 low": len(unstable)}
    assert "linearized_box" not in montecarlo(model, 1, 1)[0][0]
    assert main(["montecarlo", str(SINGLE_RATE_CASE), "--samples", "2", "--jobs", "1",
                 "--box-ends", "--out", str(tmp_path / "o")]) == 0
    assert "with one adapted estimate at an end of its box: 0/2 loops unstable\n" in (
        capsys.readouterr().out)


def test_the_nominal_distance_is_the_truth_plants_and_decay_moves_the_bound(sampled) -> None:
    """``decay`` sigma compares the radius with e^{-sigma Ts} instead of 1: the same loop."""
    model, ctl = sampled
    d = instability(model, ctl, model.P)
    assert d == instability(model, ctl, model.P, model.truth)
    sigma, ts = 0.04, model.simulation().ts
    assert instability(model, ctl, model.P, decay=sigma) == pytest.approx(
        d + 1.0 - math.exp(-sigma * ts), abs=1e-12)


@pytest.mark.parametrize("method", ["rk4", "exact"])
def test_the_period_jacobian_is_the_linear_controller_in_the_classical_loop(sampled,
                                                                           method) -> None:
    """Two constructions of the same loop: the Jacobian of one period (plant and the case's
    step method together) and the controller's own Jacobian (x, y) -> (x_next, u) by that
    method, closed around the exact ZOH plant by darcgen.simulation.linear, the classical
    baseline's loop (e = -y at rest)."""
    model, ctl = sampled
    model = model.with_simulation(step_method=method)
    s, ts = model.shape, model.simulation().ts
    P = model.P.copy()
    P[s.param_slices["gamma"]] = 0.0
    x0 = model.x0()
    free = np.setdiff1d(np.arange(s.nx), np.arange(s.nx)[s.state_slices["theta_hat"]])
    yr = np.zeros(s.nyr)

    def step(w):
        x = x0.copy()
        x[free] = w[:-1]
        x_next, u = ctl.step(x, float(w[-1]), yr, None, P, ts, method=method)
        return np.concatenate([np.asarray(x_next)[free], [float(u)]])

    J = jacobian(step, np.zeros(free.size + 1))  # noqa: N806
    m = free.size
    on_e = (J[:m, :m], -J[:m, m:], J[m:, :m], -J[m:, m:])  # u = C(z) e with e = -y
    for index in (*STABLE, *UNSTABLE):
        plant = model.plant_sample(index)
        radius = np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(plant, on_e, ts))))
        assert instability(model, ctl, model.P, plant) + 1.0 == pytest.approx(radius, abs=1e-8)


def test_the_screen_is_the_worst_over_the_nominal_and_the_screened_members(sampled) -> None:
    model, ctl = sampled
    plants = [model.plant_sample(i) for i in (*STABLE, *UNSTABLE)]
    assert screen(model, ctl, model.P) < 0.0
    assert screen(model, ctl, model.P, plants[:2]) == max(
        instability(model, ctl, model.P, p) for p in (model.truth, *plants[:2]))
    assert screen(model, ctl, model.P, plants) > 0.0


def test_the_screen_with_box_ends_rejects_the_drift_the_plain_screen_passes() -> None:
    """``[tune].box_ends``: with b_2 adapted (the set method.md 22.6 mended), the plain screen
    passes the nominal truth and the tuning family's first two screened plants, and the screen
    with the box ends does not: b_2 at the low end of its box loses the second plant, whose
    box_ends it returns. With the shipped set (b_2 not adapted) both pass."""
    model = load(SINGLE_RATE_CASE).build()
    adapted, _ = _with_b2_adapted(model)
    ctl = build_controller(model.shape, model.case.name)
    plants = screening_family(load_for_tuning(EXAMPLES / "vcm_sampled_tune.toml"))[:2]
    assert screen(adapted, ctl, adapted.P, plants) < 0.0
    distance, where = box_ends(adapted, ctl, adapted.P, plants[1])
    assert where == "b_2 low" and distance > 1e-3
    assert screen(adapted, ctl, adapted.P, plants, ends=True) == distance
    assert screen(model, ctl, model.P, plants, ends=True) < 0.0


def test_screened_members_are_the_tune_seeds(tmp_path: Path) -> None:
    """``[tune].screen`` members come from the tune seed, the simulated members among them."""
    case = tmp_path / "screened.toml"
    case.write_text(f'[case]\nextends = "{EXAMPLES / "tune_motor.toml"}"\nname = "screened"\n\n'
                    "[tune]\nsettling = 1.0\nmembers = 2\nscreen = 5\nseed = 7\n")  # fmt: skip
    model = load_for_tuning(case)
    screened, family = screening_family(model), tuning_family(model)
    assert len(screened) == 5 and len(family) == 3
    for mine, theirs in zip(screened[:2], family[1:], strict=True):
        assert (mine.A == theirs.A).all() and (mine.B == theirs.B).all()


def test_montecarlo_reports_the_linearized_loop_of_every_member(nominal_only, tmp_path: Path,
                                                                 capsys) -> None:  # fmt: skip
    out = tmp_path / "mc"
    assert main(["montecarlo", str(nominal_only), "--samples", "9", "--jobs", "1",
                 "--out", str(out)]) == 0  # fmt: skip
    record = json.loads((out / "vcm_sampled_montecarlo.json").read_text())
    rows, summary = record["runs"], record["summary"]
    distances = [r["linearized"] for r in rows]
    assert all(isinstance(d, float) for d in distances)
    assert summary["linearized_unstable"] == sum(d >= 0.0 for d in distances) > 0
    assert summary["linearized_worst"] == max(distances) == pytest.approx(
        rows[8]["linearized"])  # member 8 is the worst of the first nine
    assert summary["stable"] == 9  # 20 ms runs: every verdict "stable"
    text = capsys.readouterr().out
    assert f"{summary['linearized_unstable']}/9 loops unstable" in text


def test_the_shipped_set_holds_the_members_the_nominal_only_set_loses(sampled) -> None:
    """vcm_sampled.toml's gains, tuned with the family screened (method.md section 22.5): the
    nominal loop and the members whose linearized loop the nominal-only set loses are stable
    (the same family: same tables, same seed)."""
    model = load(SINGLE_RATE_CASE).build()
    ctl = build_controller(model.shape, model.case.name)
    old, old_ctl = sampled
    for plant in (None, *(model.plant_sample(i) for i in UNSTABLE)):
        assert instability(model, ctl, model.P, plant) < 0.0
        if plant is not None:
            assert instability(old, old_ctl, old.P, plant) > 0.0

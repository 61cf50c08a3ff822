"""The classical baseline (darcgen.analysis.baseline, darcgen.simulation.linear,
darcgen.cases.baseline, darcgen.cli.baseline): the loop against python-control's, the loop
shaping rules, the reference feedforward as the design model's inverse, and the side-by-side
report."""

from __future__ import annotations

import json
import math
from pathlib import Path

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from darcgen.analysis.baseline import Feedforward, PidLead, discrete, lightly_damped_modes
from darcgen.analysis.references import RestToRest
from darcgen.cases import load
from darcgen.cases.baseline import (
    classical_run,
    comparison,
    family_of,
    feedforward_samples,
    resolutions,
    stored_design,
    with_feedforward,
)
from darcgen.cases.schema import parse
from darcgen.cases.tune import load_for_tuning, measures
from darcgen.cli import main
from darcgen.cli.tune import excess_text
from darcgen.exceptions import CaseError, ParameterError
from darcgen.simulation.linear import closed_loop_matrix, simulate_linear

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "cases"
TS = 1e-3
#: A rigid body with a resonance at 300 rad/s (damping 0.02) and a well-damped pole.
PLANT = control.ss(control.tf([2e5], [1, 0, 0]) * control.tf([1], [1, 12, 9e4])
                   * control.tf([50], [1, 50]))  # fmt: skip


#: A minimum-phase design model of relative degree 2 with three zeros (a real one and a lightly
#: damped pair), so the inverse has both parts: Q(s) on y_r .. y_r'' and zero dynamics R/B.
DESIGN = control.ss(control.tf(3.0 * np.polymul([1, 2], [1, 1, 4]),
                               np.polymul(np.polymul([1, 1], [1, 0.6, 9]), [1, 2, 25])))
MOVE = RestToRest(2.0, 3.0, 4)  # septic: y_r .. y_r^(4) bounded


def _controller(v=(1.2, 1.0, 0.7, 0.9)):
    family = PidLead.of(PLANT, TS)
    return family, family.transfer_function(np.array(v), PLANT)


def test_the_sampled_loop_equals_python_controls_discrete_feedback() -> None:
    """y of the stepped loop equals the closed loop of ZOH(G) and Tustin(C), computed by
    python-control; the loop matrix has the closed loop's poles."""
    _, tf = _controller()
    ctl = discrete(tf, TS)
    t = np.arange(0, 401) * TS
    ref = np.minimum(t / 0.1, 1.0)
    res = simulate_linear(PLANT, ctl, t[-1], TS, reference=lambda s: np.interp(s, t, ref)[None])
    loop = control.feedback(control.sample_system(PLANT, TS, "zoh")
                            * control.sample_system(tf, TS, "tustin"), 1)  # fmt: skip
    expected = control.forced_response(loop, t, ref).outputs
    assert res.stable
    np.testing.assert_allclose(res.y, expected, rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)))
    mine = np.linalg.eigvals(closed_loop_matrix(PLANT, ctl, TS))
    theirs = np.concatenate([control.poles(loop), [0.0]])  # u_{j-1} does not act when D = 0
    for p in theirs:
        assert np.min(np.abs(mine - p)) < 1e-6


def test_unit_loop_gain_at_crossover_and_notches_above_it() -> None:
    assert lightly_damped_modes(PLANT) == [(pytest.approx(300.0), pytest.approx(0.02))]
    family, tf = _controller((math.log10(50.0), 1.0, 0.7, 0.9))
    loop = complex(np.squeeze(control.evalfr(PLANT * tf, 50j)))
    assert abs(loop) == pytest.approx(1.0, rel=1e-9)
    assert [n["omega"] for n in family.describe(np.log10([50.0, 10, 5, 8]), PLANT)["notches"]] \
        == [pytest.approx(300.0)]
    # the notch takes the resonance's peak out: |C| at 300 rad/s is ~zeta / 0.5 of its neighbours
    w = np.array([250.0, 300.0, 360.0])
    mag = np.abs(np.squeeze(control.evalfr(tf, 1j * w[1]))) / np.sqrt(
        np.prod(np.abs([np.squeeze(control.evalfr(tf, 1j * x)) for x in (w[0], w[2])])))
    assert mag < 0.2
    none = family.describe(np.log10([200.0, 10, 5, 8]), PLANT)["notches"]
    assert none == []  # a mode below 2 w_c is not notched


def test_an_unstable_design_diverges_and_its_loop_matrix_says_so() -> None:
    _, tf = _controller((math.log10(0.28 * math.pi / TS), 0.0, 0.2, 0.2))
    ctl = discrete(tf, TS)
    radius = np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(PLANT, ctl, TS))))
    res = simulate_linear(PLANT, ctl, 2.0, TS, reference=lambda t: np.ones((1, np.size(t))))
    assert radius > 1.0 and not res.stable


def test_baseline_reports_both_designs_on_the_same_plants(tmp_path: Path, capsys) -> None:
    out = tmp_path / "tuned"
    case = EXAMPLES / "tune_third_order.toml"
    assert main(["tune", str(case), "--out", str(out), "--budget", "18", "--jobs", "1"]) == 0
    report = tmp_path / "baseline"
    tuned = str(out / "third_order_tuned.toml")
    capsys.readouterr()
    assert main(["baseline", tuned, "--out", str(report), "--budget", "16", "--jobs", "1"]) == 0
    written = sorted(p.name for p in report.iterdir())  # what "wrote" lists: every file
    assert f"  wrote {report}: {', '.join(written)}\n" in capsys.readouterr().out
    record = json.loads((report / "third_order_baseline.json").read_text())
    plants = [row["plant"] for row in record["validation"]["table"]]
    assert plants == ["D-ARC, nominal", "D-ARC, Monte Carlo median", "D-ARC, Monte Carlo worst",
                      "classical, nominal", "classical, Monte Carlo median",
                      "classical, Monte Carlo worst"]  # fmt: skip
    assert record["validation"]["table"][3]["stable"]
    assert record["classical"]["crossover"] > 0
    darc = json.loads((out / "third_order_tune.json").read_text())["validation"]["table"][0]
    assert record["validation"]["table"][0] == darc  # the same D-ARC run, the same numbers
    text = (report / "third_order_baseline.md").read_text()
    assert "| classical, nominal | True |" in text
    # the verdict per objective measure, from the table's own rows
    table = record["validation"]["table"]
    weights = record["objective"]["weights"]
    assert [c["measure"] for c in record["comparison"]] == list(weights)
    for c in record["comparison"]:
        m = c["measure"]
        assert c["darc"] == table[0][m] and c["classical_worst"] == table[5][m]
        assert c["nominal"] == pytest.approx(table[0][m] / table[3][m] - 1.0, rel=1e-12)
        assert f"| {m} [" in text.split("## D-ARC against the classical design")[1]
    # the case file it writes holds the design: run from it, it scores what the report says
    written = load_for_tuning(report / "third_order_baseline.toml")
    assert written.case.baseline.feedforward and record["classical"]["feedforward"]
    again = measures(written, classical_run(written, family_of(written), stored_design(written)))
    nominal = record["validation"]["table"][3]
    for key in ("e_M", "L2_e", "L2_u"):
        assert again[key] == pytest.approx(nominal[key], rel=1e-4)


def test_no_feedforward_is_written_into_the_baseline_case(tmp_path: Path) -> None:
    case = EXAMPLES / "tune_motor.toml"
    assert main(["baseline", str(case), "--out", str(tmp_path), "--budget", "6", "--jobs", "1",
                 "--no-feedforward"]) in (0, 1)  # fmt: skip
    written = load(tmp_path / "motor_baseline.toml")
    assert not written.baseline.feedforward and len(written.baseline.design) == 4
    record = json.loads((tmp_path / "motor_baseline.json").read_text())
    assert record["classical"]["feedforward"] is False


@pytest.mark.parametrize("whole", [1, 2])
def test_a_delay_of_whole_samples_is_the_plant_times_z_to_the_minus_that(whole: int) -> None:
    """The classical loop sees the case's input delay as the D-ARC does: a delay of ``whole``
    samples equals python-control's loop with z^-whole in front of ZOH(G)."""
    _, tf = _controller()
    ctl = discrete(tf, TS)
    t = np.arange(0, 401) * TS
    ref = np.minimum(t / 0.1, 1.0)
    res = simulate_linear(PLANT, ctl, t[-1], TS, reference=lambda s: np.interp(s, t, ref)[None],
                          delay=whole * TS)  # fmt: skip
    shift = control.ss(control.tf([1.0], [1.0] + [0.0] * whole, TS))
    # in state space: the product of the transfer functions is ill-conditioned at 1e-9
    loop = control.feedback(shift * control.ss(control.sample_system(PLANT, TS, "zoh"))
                            * control.ss(*ctl, TS), 1)  # fmt: skip
    expected = control.forced_response(loop, t, ref).outputs
    np.testing.assert_allclose(res.y, expected, rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)))
    radius = np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(PLANT, ctl, TS, whole * TS))))
    assert radius == pytest.approx(np.max(np.abs(control.poles(loop))), rel=1e-9)


def test_the_feedforward_is_the_design_models_inverse() -> None:
    """Q(s) + R(s)/B(s) = A(s)/B(s) = 1/G(s) on the imaginary axis; Q has degree rho."""
    ff = Feedforward.of(DESIGN)
    assert ff.order == 2 and ff.zero_dynamics[0].shape == (3, 3)
    a, b, c, d = ff.zero_dynamics
    for w in (0.05, 0.7, 2.0, 3.0, 40.0):
        s = 1j * w
        mine = np.polyval(ff.q[::-1], s) + (c @ np.linalg.solve(s * np.eye(3) - a, b) + d).item()
        assert mine == pytest.approx(1.0 / complex(np.squeeze(control.evalfr(DESIGN, s))),
                                     rel=1e-9)  # fmt: skip


def test_the_feedforward_alone_tracks_the_design_model_exactly_in_continuous_time() -> None:
    """The design model as truth, driven by u_ff alone from rest: y = y_r to integration
    accuracy (the zero dynamics integrated with it)."""
    ff = Feedforward.of(DESIGN)
    ap, bp, cp = (np.asarray(m, dtype=float) for m in (DESIGN.A, DESIGN.B, DESIGN.C))
    af, bf, cf, df = ff.zero_dynamics
    n = ap.shape[0]

    def u_ff(t: float, xf: np.ndarray) -> float:
        yr = MOVE.derivatives(t, ff.order)
        return float(ff.q @ yr[:, 0] + cf[0] @ xf + df[0, 0] * yr[0, 0])

    def flow(t: float, x: np.ndarray) -> np.ndarray:
        xp, xf = x[:n], x[n:]
        r = float(MOVE.derivatives(t, 0)[0, 0])
        return np.concatenate([ap @ xp + bp[:, 0] * u_ff(t, xf), af @ xf + bf[:, 0] * r])

    t = np.linspace(0.0, 6.0, 301)
    sol = solve_ivp(flow, (0.0, 6.0), np.zeros(n + 3), t_eval=t, rtol=1e-12, atol=1e-13,
                    method="DOP853", max_step=0.01)  # fmt: skip
    e = cp[0] @ sol.y[:n] - MOVE.derivatives(t, 0)[0]
    assert np.max(np.abs(e)) < 1e-9 * 2.0
    # and without its zero dynamics it would not: the check has teeth
    assert np.max(np.abs(cf @ sol.y[n:])) > 1e-2


def test_the_sampled_feedforward_converges_to_tracking_as_ts_shrinks() -> None:
    """Feedforward alone (no feedback) on the design model, sampled, no delay: the error is the
    sampler's, first order in Ts (halving Ts halves it), and small."""
    ff = Feedforward.of(DESIGN)
    silent = (np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    worst = []
    for ts in (0.01, 0.005, 0.0025):
        grid = np.arange(int(round(6.0 / ts)) + 1) * ts
        uff = ff.sampled(MOVE.derivatives(grid, ff.order), ts)
        res = simulate_linear(DESIGN, silent, 6.0, ts, feedforward=uff,
                              reference=lambda t: MOVE.derivatives(t, 0))
        worst.append(np.max(np.abs(res.e)))
    assert worst[0] < 0.02 * 2.0
    for coarse, fine in zip(worst, worst[1:]):
        assert coarse / fine == pytest.approx(2.0, rel=0.1)


def test_the_feedforward_enters_the_loop_as_python_controls_second_input() -> None:
    """y of the stepped loop with u_ff equals python-control's loop of ZOH(G) and Tustin(C) with
    u_ff added at the plant input; the loop matrix does not change."""
    _, tf = _controller()
    ctl = discrete(tf, TS)
    t = np.arange(0, 401) * TS
    ref = np.minimum(t / 0.1, 1.0)
    uff = 1e-3 * np.sin(30.0 * t)
    res = simulate_linear(PLANT, ctl, t[-1], TS, reference=lambda s: np.interp(s, t, ref)[None],
                          feedforward=uff)  # fmt: skip
    g, c = control.ss(control.sample_system(PLANT, TS, "zoh")), control.ss(*ctl, TS)
    loop = control.feedback(g, c)  # u_ff -> y: G / (1 + G C)
    track = control.feedback(g * c, 1)
    expected = (control.forced_response(track, t, ref).outputs
                + control.forced_response(loop, t, uff).outputs)  # fmt: skip
    np.testing.assert_allclose(res.y, expected, rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)))
    with pytest.raises(ParameterError, match="one value per sample"):
        simulate_linear(PLANT, ctl, t[-1], TS, feedforward=uff[:-1])


def test_a_non_minimum_phase_design_model_has_no_feedforward() -> None:
    with pytest.raises(ParameterError, match="open left half-plane"):
        Feedforward.of(control.ss(control.tf([-1.0, 2.0], [1.0, 3.0, 2.0])))


def test_switching_the_feedforward_off_changes_the_run() -> None:
    """On the DC motor (design model = truth), the same classical design tracks the seek far
    closer with the feedforward than without, and [baseline].feedforward = false removes it."""
    on = load_for_tuning(EXAMPLES / "tune_motor.toml")
    off = load_for_tuning(with_feedforward(on.case, False))
    assert feedforward_samples(off) is None and np.max(np.abs(feedforward_samples(on))) > 0
    family = family_of(on)
    x = 0.5 * (family.lower + family.upper)
    with_ff, without = (measures(m, classical_run(m, family, x)) for m in (on, off))
    assert with_ff["e_M"] < 0.2 * without["e_M"]


def test_the_baseline_table_is_checked() -> None:
    head = (EXAMPLES / "tune_motor.toml").read_text()
    assert parse(head).baseline.feedforward and parse(head).baseline.design == ()
    with pytest.raises(CaseError, match=r"\[baseline\].feedforward: must be true or false"):
        parse(head + "\n[baseline]\nfeedforward = 1\n")
    with pytest.raises(CaseError, match="needs all of w_c, a, b, c; missing b, c"):
        parse(head + "\n[baseline]\nw_c = 1.0\na = 4.0\n")
    with pytest.raises(CaseError, match="has no classical design"):
        stored_design(load_for_tuning(EXAMPLES / "tune_motor.toml"))


def test_the_comparison_is_d_arcs_excess_over_the_classical_design() -> None:
    rows = comparison(["settling", "e_M"], {"settling": 3.0, "e_M": None}, {"settling": 4.0},
                      {"settling": 2.0, "e_M": 1.0}, {"settling": 5.0})  # fmt: skip
    assert rows[0]["nominal"] == pytest.approx(0.5) and rows[0]["worst"] == pytest.approx(-0.2)
    assert rows[1]["nominal"] is None and rows[1]["worst"] is None  # a run without the value


def test_the_comparison_takes_no_fraction_of_a_classical_value_at_rounding_level() -> None:
    """A classical overshoot of 1e-7 (a step's rounding) against D-ARC's 0 printed -100 %;
    below 1e-4 of the measure's scale (1 for the overshoot, the horizon for settling, the move
    for the errors) there is no excess, as in the float comparison."""
    model = load_for_tuning(EXAMPLES / "tune_third_order.toml")
    floor = resolutions(model, {"u_max": 2.0}, ["overshoot", "settling", "e_M", "L2_u"])
    assert floor == pytest.approx({"overshoot": 1e-4, "settling": 1.5e-4, "e_M": 1e-4,
                                   "L2_u": 2e-4})  # fmt: skip
    rows = comparison(["overshoot", "e_M"], {"overshoot": 0.0, "e_M": 0.2},
                      {"overshoot": 0.05, "e_M": 0.3}, {"overshoot": 9.958e-8, "e_M": 0.1},
                      {"overshoot": 0.04, "e_M": 0.2}, floor)  # fmt: skip
    assert rows[0]["nominal"] is None and rows[0]["worst"] == pytest.approx(0.25)
    assert rows[1]["nominal"] == pytest.approx(1.0) and rows[1]["worst"] == pytest.approx(0.5)
    # D-ARC's excess in the measure's unit instead, where the classical value is that small
    assert rows[0]["nominal_difference"] == pytest.approx(-9.958e-8)
    assert rows[0]["worst_difference"] is None and rows[1]["nominal_difference"] is None


def test_an_accurate_classical_design_gets_a_difference_not_a_dash() -> None:
    """A two-mass drive's classical L2_e of 4.96e-5 rad on a 1 rad move (below 1e-4 of it)
    against D-ARC's 1.29e-4: the report printed the excess as '-', as for a run without the
    value, so D-ARC being 2.6 times behind did not show (the QA pass); it is the difference in
    the measure's unit now, and '-' stays for a missing value."""
    rows = comparison(["L2_e", "overshoot", "e_M"], {"L2_e": 1.294e-4, "overshoot": 0.05,
                      "e_M": None}, {"L2_e": 7.4e-4, "overshoot": 0.0, "e_M": None},
                      {"L2_e": 4.963e-5, "overshoot": 0.0, "e_M": 1.0},
                      {"L2_e": 5.17e-5, "overshoot": 0.0, "e_M": 1.0},
                      {"L2_e": 1e-4, "overshoot": 1e-4, "e_M": 1e-4})  # fmt: skip
    texts = [[excess_text(c, k, unit) for k in ("nominal", "worst")]
             for c, unit in zip(rows, ["rad", "1", "rad"], strict=True)]  # fmt: skip
    assert texts == [["+7.98e-05 rad", "+0.000688 rad"], ["+0.05", "+0"], ["-", "-"]]


def test_baseline_says_why_the_cases_d_arc_loses_every_plant(tmp_path: Path, capsys) -> None:
    """The maglev with its current in A (b_m Ts = 24.5): the classical design holds it, D-ARC
    loses every plant, and baseline says why in the warning line that design, simulate,
    montecarlo and tune print (it printed D-ARC's row of dashes alone)."""
    text = (EXAMPLES / "maglev.toml").read_text().replace('internal_input = "mA"', "")
    case = tmp_path / "maglev.toml"
    case.write_text(text.replace("budget = 48", "budget = 1\nvalidation = 2"))
    out = tmp_path / "out"
    main(["baseline", str(case), "--out", str(out), "--jobs", "1"])
    captured = capsys.readouterr()
    assert "D-ARC, nominal:     settling = - s" in captured.out
    assert captured.err.startswith("warning: maglev.toml: b_m = 2.452e+04 in internal units")
    text = " ".join((out / "maglev_baseline.md").read_text().split())
    assert ('An excess of "-" is none: a design without the value (not stable, not settled). '
            "Where the classical value is 0 or below 1e-04 of the measure's scale") in text

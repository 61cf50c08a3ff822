"""The classical baseline (darcgen.analysis.baseline, darcgen.simulation.linear,
darcgen.cases.baseline, darcgen.cli.baseline): the loop against python-control's, the loop
shaping rules, and the side-by-side report."""

from __future__ import annotations

import json
import math
from pathlib import Path

import control
import numpy as np
import pytest

from darcgen.analysis.baseline import PidLead, discrete, lightly_damped_modes
from darcgen.cli import main
from darcgen.simulation.linear import closed_loop_matrix, simulate_linear

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "cases"
TS = 1e-3
#: A rigid body with a resonance at 300 rad/s (damping 0.02) and a well-damped pole.
PLANT = control.ss(control.tf([2e5], [1, 0, 0]) * control.tf([1], [1, 12, 9e4])
                   * control.tf([50], [1, 50]))  # fmt: skip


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


def test_baseline_reports_both_designs_on_the_same_plants(tmp_path: Path) -> None:
    out = tmp_path / "tuned"
    case = EXAMPLES / "tune_third_order.toml"
    assert main(["tune", str(case), "--out", str(out), "--budget", "18", "--jobs", "1"]) == 0
    report = tmp_path / "baseline"
    tuned = str(out / "third_order_tuned.toml")
    assert main(["baseline", tuned, "--out", str(report), "--budget", "16", "--jobs", "1"]) == 0
    record = json.loads((report / "third_order_baseline.json").read_text())
    plants = [row["plant"] for row in record["validation"]["table"]]
    assert plants == ["D-ARC, nominal", "D-ARC, Monte Carlo median", "D-ARC, Monte Carlo worst",
                      "classical, nominal", "classical, Monte Carlo median",
                      "classical, Monte Carlo worst"]  # fmt: skip
    assert record["validation"]["table"][3]["stable"]
    assert record["classical"]["crossover"] > 0
    darc = json.loads((out / "third_order_tune.json").read_text())["validation"]["table"][0]
    assert record["validation"]["table"][0] == darc  # the same D-ARC run, the same numbers
    assert "| classical, nominal | True |" in (report / "third_order_baseline.md").read_text()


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

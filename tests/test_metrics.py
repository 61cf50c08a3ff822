"""Settling time, overshoot and the Monte Carlo envelope (darcgen.analysis.metrics), and what
`darcgen simulate` / `montecarlo` write of them.

The analytic responses have known answers: an underdamped second-order step response overshoots
by exp(-pi zeta / sqrt(1 - zeta^2)), and its 2 % settling time is the last instant at which
|y - 1| = 0.02 (found here by root finding on the formula, independently of the grid); a
first-order one never overshoots and settles at tau ln 50.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.optimize
from test_case import BASE, case_text

from darcgen.analysis.metrics import binned, envelope, overshoot, settling_time
from darcgen.cases import parse
from darcgen.cases.runs import metrics, run
from darcgen.cli import main
from darcgen.exceptions import ParameterError

ZETA, OMEGA = 0.3, 2.0


def second_order(t: np.ndarray) -> np.ndarray:
    wd = OMEGA * math.sqrt(1 - ZETA**2)
    return 1 - np.exp(-ZETA * OMEGA * t) * (np.cos(wd * t) + ZETA / math.sqrt(1 - ZETA**2)
                                            * np.sin(wd * t))  # fmt: skip


def last_crossing(f, band: float, t_max: float) -> float:
    """The last t in (0, t_max) with |f(t) - 1| = band (dense bracketing, then brentq)."""
    t = np.linspace(0, t_max, 200001)
    g = np.abs(f(t) - 1) - band
    k = np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:]))[-1]
    return scipy.optimize.brentq(lambda x: abs(float(f(np.array([x]))[0]) - 1) - band, t[k],
                                 t[k + 1], xtol=1e-14)  # fmt: skip


def test_second_order_overshoot_is_analytic():
    t_peak = math.pi / (OMEGA * math.sqrt(1 - ZETA**2))
    t = np.linspace(0, 10 * t_peak, 10001)  # the grid holds t_peak itself (index 1000)
    expected = math.exp(-math.pi * ZETA / math.sqrt(1 - ZETA**2))
    assert overshoot(second_order(t), 0.0, 1.0) == pytest.approx(expected, rel=1e-12)
    # a move downwards (1 -> 0) overshooting below 0 by the same fraction
    assert overshoot(1 - second_order(t), 1.0, 0.0) == pytest.approx(expected, rel=1e-12)


def test_second_order_settling_time_to_two_percent():
    h = 1e-4
    t = np.arange(0, 20.0, h)
    exact = last_crossing(second_order, 0.02, 20.0)
    value = settling_time(t, second_order(t) - 1, 0.02, 0.0)
    assert exact <= value < exact + h
    # the textbook estimate 4 / (zeta omega) is only an estimate; the exact value is below it
    assert value < 4 / (ZETA * OMEGA)


def test_first_order_settling_and_no_overshoot():
    tau, h = 0.5, 1e-5
    t = np.arange(0, 5.0, h)
    y = 1 - np.exp(-t / tau)
    assert overshoot(y, 0.0, 1.0) == 0.0
    value = settling_time(t, y - 1, 0.02, 0.0)
    assert tau * math.log(50) <= value < tau * math.log(50) + h


def test_settling_time_window_and_never():
    t = np.arange(10.0)
    e = np.array([5, 5, 5, 0.1, 0.1, 3, 0.1, 0.1, 0.1, 0.1])
    assert settling_time(t, e, 0.5, 0.0) == 6.0
    assert settling_time(t, e, 0.5, 2.0) == 4.0  # measured from the start of the window
    assert settling_time(t, e, 0.5, 6.0) == 0.0
    assert settling_time(t, e, 0.5, 3.0, stop=5.0) == 0.0  # the excursion at 5 is after stop
    assert settling_time(t, np.r_[e[:-1], 3.0], 0.5, 0.0) is None  # outside at the end
    assert settling_time(t, e, 0.5, 20.0) is None  # no sample in the window
    with pytest.raises(ParameterError, match="needs a move"):
        overshoot(e, 1.0, 1.0)


def test_binned_envelope_keeps_every_extreme():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 1003)
    runs = [rng.standard_normal(t.size) for _ in range(5)]
    env = envelope([binned(t, e, 10) for e in runs])
    starts = np.linspace(0, t.size, 11).astype(int)
    for j in range(10):
        chunk = np.array([e[starts[j] : starts[j + 1]] for e in runs])
        assert env.lower[j] == chunk.min() and env.upper[j] == chunk.max()
        assert env.median[j] == np.median([e[starts[j]] for e in runs])
        assert env.time[j] == t[starts[j]]
    assert env.runs == 5
    with pytest.raises(ParameterError, match="share one time grid"):
        envelope([binned(t, runs[0], 10), binned(t + 1, runs[1], 10)])


METRICS_TABLE = "\n[metrics]\nsettle_band = 0.01\n"


def test_simulate_writes_the_time_series_and_the_new_metrics(tmp_path: Path, capsys) -> None:
    text = case_text(append=METRICS_TABLE)
    (tmp_path / "t.toml").write_text(text)
    out = tmp_path / "sim"
    assert main(["simulate", str(tmp_path / "t.toml"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    model = parse(text, "t.toml").build()
    res = run(model)
    u = model.units
    with np.load(out / "t_simulation.npz") as series:
        assert sorted(series.files) == ["e", "t", "u", "y", "y_r"]
        for key, mine, factor in (("t", res.time, u.time_factor), ("y", res.y, u.output_factor),
                                  ("y_r", res.yr, u.output_factor),
                                  ("e", res.e, u.output_factor), ("u", res.u, u.input_factor)):
            np.testing.assert_array_equal(series[key], mine / factor)  # exact round trip
        t, y, e = series["t"], series["y"], series["e"]
    record = json.loads((out / "t_simulation.json").read_text())["metrics"]
    assert record == metrics(model, res)
    # the file's band (0.01 um) after the move's end (2 s), from the written series
    assert record["settling_time"] == settling_time(t, e, 0.01, 2.0)
    assert record["overshoot"] == overshoot(y, 0.0, 1.0)
    assert record["settling_time"] is not None and record["overshoot"] > 0
    assert f"settling_time = {record['settling_time']:.4g} s" in printed
    # the default band is 2 % of the move: wider, so it settles no later
    default = metrics(parse(BASE, "t.toml").build(), res)
    assert default["settling_time"] <= record["settling_time"]
    assert default["settling_time"] == settling_time(t, e, 0.02, 2.0)


LISTED = """
[family]
kind = "modal"
[[family.member]]
frequency = [0.05]
[[family.member]]
damping = [0.5]
loop_gain = 0.1
"""


def test_montecarlo_writes_envelope_and_histograms(tmp_path: Path) -> None:
    text = case_text(append=LISTED)
    (tmp_path / "t.toml").write_text(text)
    out = tmp_path / "mc"
    assert main(["montecarlo", str(tmp_path / "t.toml"), "--jobs", "1", "--out", str(out)]) == 0
    record = json.loads((out / "t_montecarlo.json").read_text())
    assert record["samples"] == 2 and record["family"] == "modal"  # the listed members, all
    assert (out / "t_montecarlo_histograms.png").read_bytes().startswith(b"\x89PNG")
    assert (out / "t_montecarlo_envelope.png").read_bytes().startswith(b"\x89PNG")
    model = parse(text, "t.toml").build()
    errors = []
    for i in range(2):
        res = run(model, model.plant_sample(i))
        assert res.stable
        errors.append(res.e / model.units.output_factor)
        assert record["runs"][i]["settling_time"] == metrics(model, res)["settling_time"]
    with np.load(out / "t_montecarlo_envelope.npz") as env:
        starts = np.linspace(0, errors[0].size, env["t"].size + 1).astype(int)
        for j in (0, env["t"].size // 2, env["t"].size - 1):
            chunk = np.array([e[starts[j] : starts[j + 1]] for e in errors])
            assert env["e_min"][j] == chunk.min() and env["e_max"][j] == chunk.max()
            assert env["e_median"][j] == np.median([e[starts[j]] for e in errors])


def test_montecarlo_listed_family_refuses_more_samples(tmp_path: Path, capsys) -> None:
    (tmp_path / "t.toml").write_text(case_text(append=LISTED))
    assert main(["montecarlo", str(tmp_path / "t.toml"), "--samples", "3"]) == 2
    err = capsys.readouterr().err
    assert err == "error: --samples must be in 1..2 (the family lists 2 members), got 3\n"


def test_montecarlo_without_a_settling_window_counts_no_run_unsettled(tmp_path: Path,
                                                                      capsys) -> None:  # fmt: skip
    """A disturbance from t = 1.5 s, before the 2 s move is over: no settling time can be
    measured, so no run is reported as one that did not settle."""
    text = case_text(append=LISTED + "\n[disturbance]\nt_on = 1.5\nconstant = 0.001\n")
    (tmp_path / "t.toml").write_text(text)
    out = tmp_path / "mc"
    assert main(["montecarlo", str(tmp_path / "t.toml"), "--jobs", "1", "--out", str(out)]) == 0
    assert "did not settle" not in capsys.readouterr().out
    record = json.loads((out / "t_montecarlo.json").read_text())
    assert [r["stable"] for r in record["runs"]] == [True, True]
    assert [r["settling_time"] for r in record["runs"]] == [None, None]
    assert record["summary"]["unsettled"] == 0
    # the same runs with a window, a band too narrow to settle in: both counted
    text = case_text(append=LISTED + "\n[metrics]\nsettle_band = 1e-9\n")
    (tmp_path / "t.toml").write_text(text)
    assert main(["montecarlo", str(tmp_path / "t.toml"), "--jobs", "1", "--out", str(out)]) == 0
    assert "2 stable runs did not settle" in capsys.readouterr().out
    assert main(["montecarlo", str(tmp_path / "t.toml"), "--jobs", "1", "--out", str(out),
                 "--samples", "1"]) == 0  # fmt: skip
    assert "  1 stable run did not settle (not in" in capsys.readouterr().out  # not "1 ... runs"


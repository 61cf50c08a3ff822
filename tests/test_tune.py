"""darcgen tune (darcgen.analysis.tune, darcgen.cases.tune, darcgen.cli.tune): the seek
measures, the screen against the simulator, a tuned design that is stable, and --resume."""

from __future__ import annotations

import dataclasses
import json
import math
import pickle
import sys
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from darcgen.analysis.tune import MAX_BUDGET, REJECTED, search, seek_measures, weighted
from darcgen.cases import Model, load, parse
from darcgen.cases.runs import metrics, run
from darcgen.cases.tune import (
    load_for_tuning,
    parameters_of,
    screen,
    space_of,
    tune,
    tuned_case_text,
    tuning_family,
)
from darcgen.cli import main
from darcgen.exceptions import ParameterError
from darcgen.pipeline import build_controller
from darcgen.simulation import simulate

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "cases"
THIRD = EXAMPLES / "tune_third_order.toml"
MOTOR = EXAMPLES / "tune_motor.toml"
HDD = EXAMPLES / "hdd_servo.toml"


def _hdd_text(internal_input: str) -> str:
    """hdd_servo.toml with another internal input unit and a [tune] table."""
    text = HDD.read_text()
    assert 'internal_input = "uA20"' in text
    return (text.replace('internal_input = "uA20"', f'internal_input = "{internal_input}"')
            + "\n[tune]\nsettling = 1.0\nband = 0.1\nmembers = 1\nseed = 7\n")


def test_seek_measures_of_responses_with_known_settling_and_overshoot() -> None:
    t = np.linspace(0.0, 10.0, 100_001)
    first = 2.0 * (1.0 - np.exp(-t))  # |y - 2| = 2 e^-t <= 0.02 from t = ln 100 on
    settling, overshoot = seek_measures(t, first, 2.0, 0.0, 10.0, 0.02)
    assert settling == pytest.approx(math.log(100.0), abs=1e-4) and overshoot == 0.0
    zeta, wn = 0.2, 3.0  # a second-order step: overshoot exp(-pi zeta / sqrt(1 - zeta^2))
    wd = wn * math.sqrt(1 - zeta**2)
    second = -(1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
    _, overshoot = seek_measures(t, second, -1.0, 0.0, 10.0, 0.01)
    assert overshoot == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-6)
    late, _ = seek_measures(t, first, 2.0, 1.0, 3.0, 0.02)  # not settled in the window
    assert late == pytest.approx(2.0, abs=1e-3)


def test_weighted_objective_is_infinite_without_a_weighted_value() -> None:
    assert weighted({"e_M": 2.0, "L2_e": None}, {"e_M": 3.0, "L2_e": 0.0}) == 6.0
    assert weighted({"e_M": 2.0, "L2_e": None}, {"e_M": 3.0, "L2_e": 1.0}) == math.inf


def test_the_screen_agrees_with_the_simulated_loop() -> None:
    """Candidates the screen passes run stable from a perturbed start without a reference;
    those it rejects diverge or grow (the screen's linear map is the simulator's loop)."""
    model = load_for_tuning(THIRD)
    space, ctl = space_of(model), build_controller(model.shape, model.case.name)
    rng = np.random.default_rng(2)
    seen = {True: 0, False: 0}
    for _ in range(40):
        v = space.lower + (space.upper - space.lower) * rng.random(space.lower.size)
        v[space.names.index("gamma_a")] = v[space.names.index("gamma_b")] = space.lower[-1]
        P = parameters_of(model, space, v)
        passed = screen(model, ctl, P) < 0.0
        trial = dataclasses.replace(model, P=P)
        sim = trial.simulation()
        res = simulate(trial.truth, ctl, P, sim.horizon, sim.ts, mode="sampled",
                       x0=trial.x0(), xp0=np.full(trial.truth.nstates, 1e-3))  # fmt: skip
        assert res.stable == passed, (v, res.verdict)
        seen[passed] += 1
    assert seen[True] and seen[False]


def test_the_tuning_family_is_not_the_validation_family() -> None:
    model = load_for_tuning(MOTOR)
    family = tuning_family(model)
    assert family[0] is model.truth and len(family) == 1 + model.case.tune.members
    validation = [model.plant_sample(i) for i in range(model.case.tune.members)]
    for mine, theirs in zip(family[1:], validation, strict=True):
        assert not np.allclose(np.asarray(mine.A), np.asarray(theirs.A))


def test_tune_reaches_a_stable_sampled_design_without_gains_given(tmp_path: Path, capsys,
                                                                 monkeypatch) -> None:  # fmt: skip
    assert "[gains]" not in THIRD.read_text()
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # a person watching: the bar shows
    out = tmp_path / "out"
    assert main(["tune", str(THIRD), "--out", str(out), "--budget", "27", "--jobs", "1"]) == 0
    tuned = out / "third_order_tuned.toml"
    assert 'extends = "' in tuned.read_text() and "[gains]" in tuned.read_text()
    model = load(tuned).build()
    assert model.case.simulation.mode == "sampled"
    res = run(model)
    assert res.stable and res.verdict == "stable"
    record = json.loads((out / "third_order_tune.json").read_text())
    nominal = record["validation"]["table"][0]
    assert nominal["stable"] and nominal["settling"] < 1.0
    trace = [v for _, v in record["search"]["trace"]]
    assert trace == sorted(trace, reverse=True) and record["search"]["best"] == trace[-1]
    for name in ("third_order_tune.md", "third_order_trace.png", "third_order_response.png"):
        assert (out / name).stat().st_size > 0
    seen = capsys.readouterr()
    written = sorted(p.name for p in out.iterdir())  # what "wrote" lists: every file, no other
    assert f"  wrote {out}: {', '.join(written)}\n" in seen.out
    assert "tune [" in seen.err
    assert main(["simulate", str(tuned), "--out", str(tmp_path / "sim")]) == 0


def test_resume_continues_to_the_uninterrupted_result(tmp_path: Path) -> None:
    whole, part = tmp_path / "whole", tmp_path / "part"
    common = [str(THIRD), "--jobs", "1", "--seed", "5"]
    assert main(["tune", *common, "--out", str(whole), "--budget", "27"]) == 0
    assert main(["tune", *common, "--out", str(part), "--budget", "9"]) == 0
    assert main(["tune", *common, "--out", str(part), "--budget", "27", "--resume"]) == 0
    records = [json.loads((d / "third_order_tune.json").read_text())["search"]
               for d in (whole, part)]  # fmt: skip
    assert records[0] == records[1] and records[0]["evaluations"] == 27
    texts = [(d / "third_order_tuned.toml").read_text() for d in (whole, part)]
    assert texts[0] == texts[1]


def test_search_state_is_replaced_each_generation(tmp_path: Path) -> None:
    state = tmp_path / "s.pkl"
    calls = []

    def batch(cands):
        calls.append(state.exists())
        return [float(np.sum((c - 0.3) ** 2)) for c in cands]

    result = search(batch, [0.0, 0.0], [1.0, 1.0], 30, 1, state, progress=False)
    assert calls[0] is False and all(calls[1:]) and state.exists()
    assert result.best_value < 0.01 and result.rejected == 0
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())


@pytest.mark.parametrize(("edit", "message"), [
    ("L2_e = 1.0\nseed = 1\n", "[tune].seed: must differ from [simulation].seed = 1"),
    ("", "[tune]: give a weight > 0 to at least one of settling"),
    ("L2_e = 1.0\nobserver = [2.0, 1.0]\n", "[tune].observer: must be [low, high] with low < high"),
    ("L2_e = 1.0\nscreen = -1\n", "[tune].screen: must be >= 0"),
    ("L2_e = 1.0\nscreen = 2.5\n", "[tune].screen: must be an integer"),
    ("L2_e = 1.0\ndecay = -1.0\n", "[tune].decay: must be >= 0"),
    ("L2_e = 1.0\nbox_ends = 1\n", "[tune].box_ends: must be true or false, got number 1"),
    ("L2_e = 1.0\ncertified = \"yes\"\n", "[tune].certified: must be true or false"),
])  # fmt: skip
def test_tune_table_errors_are_one_line(tmp_path: Path, capsys, edit: str, message: str) -> None:
    text = THIRD.read_text().split("\n[tune]\n")[0] + "[tune]\n" + edit
    case = tmp_path / "bad.toml"
    case.write_text(text)
    out = tmp_path / "out"
    assert main(["tune", str(case), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: bad.toml: ") and message in err[0]
    assert not out.exists()


@pytest.mark.parametrize("command", ["tune", "baseline"])
@pytest.mark.parametrize(("edit", "message"), [
    (None, "[tune]: table is required by darcgen tune and darcgen baseline"),
    ("k = 0", "[design].k: dynamic order k must be in 0..n - rho = 0, got k = 5"),
])  # fmt: skip
def test_a_case_refused_when_built_writes_nothing(tmp_path: Path, capsys, command: str,
                                                  edit: str | None, message: str) -> None:
    """Errors found when the case is built (no [tune], a k out of range) came after the
    output directory was made: the refused run left it behind, empty."""
    if edit is None:  # a case with gains, but nothing to tune on
        text = (EXAMPLES / "third_order.toml").read_text()
    else:
        text = THIRD.read_text().replace(edit, "k = 5")
    case = tmp_path / "bad.toml"
    case.write_text(text)
    out = tmp_path / "out"
    assert main([command, str(case), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("command", ["tune", "baseline"])
def test_a_zero_budget_is_refused_not_replaced_by_the_cases(tmp_path: Path, capsys,
                                                            command: str) -> None:  # fmt: skip
    """--budget 0 was read as "not given" and ran [tune].budget's search; the refusal names
    the flag and its range."""
    case = tmp_path / "small.toml"
    case.write_text(THIRD.read_text().replace("budget = 120", "budget = 1\nvalidation = 1"))
    out = tmp_path / "out"
    assert main([command, str(case), "--budget", "0", "--jobs", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: argument --budget: must be an integer in 1..1000000, got 0"]
    assert not out.exists()


@pytest.mark.parametrize("command", ["tune", "baseline"])
@pytest.mark.parametrize("seed", ["-1", "-2", str(2**32 - 1)])
def test_a_seed_cma_cannot_take_is_one_error_line(tmp_path: Path, capsys, command: str,
                                                  seed: str) -> None:  # fmt: skip
    """--seed -1 ran a search seeded from the clock (cma takes seed + 1 = 0 as 'time'), so its
    'seed -1' and --resume promised a repeatable search it was not; -2 and 2**32 - 1 were
    NumPy's ValueError traceback."""
    out = tmp_path / "out"
    assert main([command, str(THIRD), "--seed", seed, "--budget", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: argument --seed: must be an integer in 0..{2**32 - 2}, got {seed}"]
    assert not out.exists()


def test_search_refuses_a_seed_cma_cannot_take(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match=r"seed must be in 0\.\.4294967294, got -1"):
        search(lambda c: [0.0] * len(c), [0.0], [1.0], 1, -1, tmp_path / "state.pkl")


@pytest.mark.parametrize("budget", [0, MAX_BUDGET + 1])
def test_search_refuses_a_budget_outside_its_range(tmp_path: Path, budget: int) -> None:
    with pytest.raises(ParameterError, match=rf"budget must be in 1\.\.{MAX_BUDGET}, got {budget}"):
        search(lambda c: [0.0] * len(c), [0.0], [1.0], budget, 0, tmp_path / "state.pkl")
    assert not (tmp_path / "state.pkl").exists()


def test_a_case_without_gains_or_tune_is_refused(tmp_path: Path, capsys) -> None:
    case = tmp_path / "bare.toml"
    case.write_text(THIRD.read_text().split("\n[tune]\n")[0])
    assert main(["simulate", str(case), "--out", str(tmp_path / "o")]) == 2
    assert "[gains]: table is required" in capsys.readouterr().err


def test_a_tuned_case_of_a_case_that_extends_copies_its_own_tables(tmp_path: Path) -> None:
    (tmp_path / "base.toml").write_text(THIRD.read_text().split("\n[tune]\n")[0])
    child = tmp_path / "child.toml"
    child.write_text('[case]\nextends = "base.toml"\n\n[tune]\nL2_e = 1.0\nmembers = 1\n')
    out = tmp_path / "o"
    out.mkdir()
    gains = {"observer_poles": [-1.0, -2.0, -3.0], "gamma": [0.0] * 7, "w_scale": 0.0,
             "delta": 0.0, "f": [1.0] * 3, "g": [0.0] * 3, "kappa": [0.0] * 3,
             "d": [0.0] * 3, "r": [1.0] * 3}  # fmt: skip
    (out / "t.toml").write_text(tuned_case_text(child, out, "t", gains))
    case = load(out / "t.toml")
    assert case.tune is not None and case.tune.members == 1 and dict(case.gains)["f"] == (1.0,) * 3
    assert REJECTED > 1e9


def test_the_gain_space_of_a_sampled_rigid_body_is_scaled_from_ts_not_the_input_unit() -> None:
    """The HDD design model is a rigid body (no nonzero pole). Its default space is scaled from
    w_m = 0.1 / Ts, so a change of the internal input unit (b_m x 50) leaves it alone, where
    b_m^(1/rho) moved every bound by sqrt(50) and put the f's of the stable region outside."""
    fine, coarse = (load_for_tuning(parse(_hdd_text(u), "hdd.toml", stem="hdd",
                                          directory=EXAMPLES)) for u in ("uA20", "mA"))  # fmt: skip
    assert coarse.theta[2] == pytest.approx(50.0 * fine.theta[2], rel=1e-12)
    a, b = space_of(fine), space_of(coarse)
    np.testing.assert_array_equal(a.lower, b.lower)
    np.testing.assert_array_equal(a.upper, b.upper)
    ts = fine.simulation().ts
    lo, hi = 10.0 ** a.lower, 10.0 ** a.upper
    i, j = a.names.index("observer"), a.names.index("f1")
    np.testing.assert_allclose([lo[i], hi[i], lo[j], hi[j]], [0.05 / ts, 1.0 / ts, 1e-4 / ts,
                                                              3.0 / ts], rtol=1e-12)  # fmt: skip
    shipped = dict(load(HDD).gains)  # the tuned gains of the example lie inside the space
    assert lo[i] <= min(abs(p) for p in shipped["observer_poles"]) <= hi[i]
    assert all(lo[j] <= f <= hi[j] for f in shipped["f"])


def test_tune_warns_when_b_m_ties_the_error_loop_above_the_sampling_rate(tmp_path: Path) -> None:
    """In mA the rigid body's b_m is 47 per ms^2 (b_m Ts = 1.41): z_1 and z_2 are coupled by
    +-b_m, so no gains slow the error loop below b_m; the screen rejects every candidate and
    tune says why. In the example's units (b_m = 0.94) it does not warn."""
    runs = {}
    for unit in ("mA", "uA20"):
        case = tmp_path / f"hdd_{unit}.toml"
        case.write_text(_hdd_text(unit))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            runs[unit] = tune(case, tmp_path / f"{unit}.pkl", budget=1, progress=False).result
        runs[unit + " warned"] = [str(w.message) for w in caught if "b_m Ts" in str(w.message)]
    assert len(runs["mA warned"]) == 1 and "b_m Ts = 1.41:" in runs["mA warned"][0]
    assert runs["mA"].rejected == runs["mA"].evaluations > 0
    assert not runs["uA20 warned"] and runs["uA20"].rejected < runs["uA20"].evaluations


def test_the_score_screens_with_the_cases_decay(tmp_path: Path) -> None:
    """``[tune].decay`` reaches the screen: the centre of the space (rejected unsimulated at
    REJECTED + its distance) is 0.5 farther from e^{-decay Ts} = 0.5 than from 1."""
    from darcgen.cases import tune as tune_module

    def centre_score(extra: str) -> float:
        case = tmp_path / "decay.toml"
        case.write_text(THIRD.read_text() + extra)
        model = load_for_tuning(case)
        tune_module._load_worker(model.case)
        return tune_module._score(tuple(space_of(model).start()))

    plain = centre_score("")
    assert plain > REJECTED
    halving = centre_score(f"decay = {math.log(2.0) / 1e-3!r}\n")  # per s, Ts = 1 ms
    assert halving - plain == pytest.approx(0.5, abs=1e-3)  # REJECTED = 2e12 keeps ~1e-4


def test_a_tuned_case_keeps_the_sub_tables_it_copies(tmp_path: Path) -> None:
    """vcm_sampled_tune.toml's [units.define] (its input unit, 11.5 mV) is copied as a table:
    the tuned file runs in the same units (it was written as a list, which the loader refuses)."""
    source = EXAMPLES / "vcm_sampled_tune.toml"
    out = tmp_path / "o"
    out.mkdir()
    shipped = EXAMPLES.parent.parent / "darcgen" / "cases" / "vcm_sampled.toml"
    gains = tomllib.loads(shipped.read_text())["gains"]
    (out / "t.toml").write_text(tuned_case_text(source, out, "t", gains))
    tuned, theirs = load(out / "t.toml").build(), load_for_tuning(source)
    assert tuned.units.internal_input == "mV12"
    assert tuned.units.input_factor == pytest.approx(theirs.units.input_factor, rel=1e-15)
    assert tuned.units.input_factor == pytest.approx(1.0 / 0.0115, rel=1e-12)


def test_the_multirate_tuning_case_is_the_sampled_one_at_two_inputs_per_sample(
        tmp_path: Path) -> None:  # fmt: skip
    """vcm_multirate_tune.toml is vcm_sampled_tune.toml with [simulation].multirate = 2 (the
    same design, start and search), and the file tune writes runs at the rate it was tuned at."""
    one, two = (load_for_tuning(EXAMPLES / name)
                for name in ("vcm_sampled_tune.toml", "vcm_multirate_tune.toml"))  # fmt: skip
    assert (one.simulation().multirate, two.simulation().multirate) == (1, 2)
    assert dataclasses.replace(two.case.simulation, multirate=1) == one.case.simulation
    assert two.shape == one.shape and two.case.tune == one.case.tune
    np.testing.assert_array_equal(two.P, one.P)
    out = tmp_path / "o"
    out.mkdir()
    shipped = EXAMPLES.parent.parent / "darcgen" / "cases" / "vcm_sampled.toml"
    gains = tomllib.loads(shipped.read_text())["gains"]
    source = EXAMPLES / "vcm_multirate_tune.toml"
    (out / "t.toml").write_text(tuned_case_text(source, out, "t", gains))
    assert load(out / "t.toml").build().simulation().multirate == 2


@pytest.mark.parametrize("ends", [False, True])
def test_the_report_says_what_the_screen_held(tmp_path: Path, monkeypatch, ends: bool) -> None:
    """The screen's settings reach the record and the report, and ``box_ends`` the screen: each
    candidate the plain screen passes on a plant has its box ends checked there."""
    from darcgen.cases import tune as tune_module

    checked: list[bool] = []
    monkeypatch.setattr(tune_module, "box_ends", lambda *a: checked.append(True))
    case = tmp_path / "screened.toml"
    flag = str(ends).lower()
    case.write_text(THIRD.read_text() + f"screen = 2\ndecay = 0.5\nbox_ends = {flag}\n")
    out = tmp_path / "out"
    assert main(["tune", str(case), "--out", str(out), "--budget", "6", "--jobs", "1"]) == 0
    record = json.loads((out / "third_order_tune.json").read_text())
    objective = record["objective"]
    assert (objective["screen"], objective["decay"], objective["box_ends"]) == (2, 0.5, ends)
    assert bool(checked) == ends
    text = " ".join((out / "third_order_tune.md").read_text().split())
    assert "on the nominal truth and 2 plants of the tuning family, every mode decaying at 0.5 " \
           "per s at least" in text
    assert ("with each adapted estimate at each end of its box" in text) == ends


def test_a_search_without_a_stable_candidate_says_what_to_do(tmp_path: Path, capsys) -> None:
    """Observer poles far beyond 1 / Ts: no candidate holds the loop. The command exits 1 and
    says so, and how to go on; it printed only 'best objective 1e+12' and a row of dashes."""
    case = tmp_path / "fast.toml"
    case.write_text(THIRD.read_text().replace(
        "budget = 120", "budget = 1\nvalidation = 1\nobserver = [5000.0, 6000.0]"))
    out = tmp_path / "out"
    assert main(["tune", str(case), "--jobs", "1", "--out", str(out)]) == 1
    printed = capsys.readouterr().out
    assert (f"the gains found do not hold the nominal loop (no stable candidate yet): continue "
            f"the search with --resume --out {out} and a larger --budget") in printed
    assert (out / "third_order_tuned.toml").is_file()  # kept: the search can be resumed


@pytest.mark.parametrize("command", ["tune", "baseline"])
def test_simulation_flags_search_and_write_what_the_file_with_those_keys_would(
        tmp_path: Path, command: str) -> None:  # fmt: skip
    """tune and baseline take --ts/--multirate like the case commands: the search and the case
    file it writes equal those of the file with the keys written in, and differ without them."""
    edited = tmp_path / "edited" / THIRD.name
    edited.parent.mkdir()
    text = THIRD.read_text()
    assert "ts = 1e-3\n" in text
    edited.write_text(text.replace("ts = 1e-3\n", "ts = 5e-4\nmultirate = 2\n"))
    kind = "tune" if command == "tune" else "baseline"
    written = "third_order_tuned.toml" if command == "tune" else "third_order_baseline.toml"
    runs = {"flags": ([str(THIRD), "--ts", "0.0005", "--multirate", "2"]),
            "file": [str(edited)], "plain": [str(THIRD)]}
    records, cases = {}, {}
    for label, args in runs.items():
        out = tmp_path / label
        assert main([command, *args, "--out", str(out), "--budget", "6", "--jobs", "1"]) in (0, 1)
        records[label] = json.loads((out / f"third_order_{kind}.json").read_text())
        cases[label] = load(out / written)
    assert records["flags"]["search"] == records["file"]["search"]
    assert records["flags"]["validation"] == records["file"]["validation"]
    assert records["flags"]["search"] != records["plain"]["search"]
    assert records["flags"]["case"].endswith("tune_third_order.toml (with --ts 0.0005 "
                                             "--multirate 2)")  # fmt: skip
    sim = cases["flags"].simulation
    assert (sim.ts, sim.multirate) == (cases["file"].simulation.ts, 2)
    assert sim == cases["file"].simulation and cases["plain"].simulation.multirate == 1


def test_a_resume_of_another_objective_is_refused_and_changes_nothing(tmp_path: Path,
                                                                     capsys) -> None:  # fmt: skip
    """The state names the case (flags included), the box and the seed it was started on:
    resuming it with other flags or another --seed is one error line, and the state is left as
    it was."""
    out = tmp_path / "out"
    assert main(["tune", str(THIRD), "--out", str(out), "--budget", "6", "--jobs", "1"]) in (0, 1)
    state = out / "third_order_tune_state.pkl"
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    assert main(["tune", str(THIRD), "--out", str(out), "--budget", "12", "--jobs", "1",
                 "--resume", "--multirate", "2"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: cannot resume from {state}: it holds "
                                               "a search of another objective")  # fmt: skip
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # another --seed: the seed-0 search went on and its report said seed 3 (the QA pass)
    assert main(["tune", str(THIRD), "--out", str(out), "--budget", "12", "--jobs", "1",
                 "--resume", "--seed", "3"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: cannot resume from {state}: it holds the search of --seed 0, not "
                   "of --seed 3; resume with the seed it started with, or run without --resume "
                   "into an empty --out"]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    state.write_bytes(pickle.dumps(("not", "a", "state")))
    assert main(["tune", str(THIRD), "--out", str(out), "--budget", "12", "--jobs", "1",
                 "--resume"]) == 2  # fmt: skip
    assert "not a search state of this darcgen" in capsys.readouterr().err


def test_a_run_that_does_not_settle_is_reported_so_not_as_its_score() -> None:
    """A run not settled by the end of its window scores the whole window (plus half a step), a
    penalty the objective needs; the validation table printed it as a settling time past the
    horizon (the QA pass's maglev: 'Monte Carlo worst | 0.5005' s of a 0.5 s run, and an
    excess of +189 % over the classical design). measures says it did not settle, and the
    rows print that and how many runs."""
    from darcgen.cases.tune import measures
    from darcgen.cli.tune import cell, format_row, row_of, summary_rows

    model = load(EXAMPLES / "maglev.toml").build()
    ctl = build_controller(model.shape, model.case.name)
    cut = model.with_simulation(horizon=0.25)  # the nominal run settles at 0.284 s
    settled, unsettled = ({"stable": True, **measures(m, run(m, m.truth, ctl))}
                          for m in (model, cut))  # fmt: skip
    assert settled["settled"] and 0.2 < settled["settling"] < 0.5
    assert unsettled["settled"] is False and unsettled["settling"] == pytest.approx(0.2505)
    assert cell(row_of("D-ARC, nominal", unsettled), "settling") == "not settled"
    assert "settling = not settled, overshoot = " in format_row(cut, unsettled)
    early = {**unsettled, "settling": 0.2, "settled": True, "e_M": 0.1}  # one window for all
    median, worst = summary_rows("D-ARC", [early, early, unsettled])
    assert cell(median, "settling") == "0.2" and median.get("unsettled") is None
    assert cell(worst, "settling") == "not settled (1 run)" and worst["settling"] is None
    assert cell(worst, "e_M") == f"{max(0.1, unsettled['e_M']):.4g}"


def test_the_reports_case_path_cannot_break_its_markdown(tmp_path: Path) -> None:
    """The case path reaches the report as the user typed it, inside a code span: a backtick
    in it ended the span (``Case `odd `q` é.toml` ``); it goes through md_comment as every
    other user string of a template does, so the line is one span of printable ASCII."""
    from darcgen.emit.core import escape

    case = tmp_path / "odd `q` é.toml"
    text = (EXAMPLES / "thermal_block.toml").read_text().replace("budget = 40", "budget = 1\n"
                                                                  "validation = 1")  # fmt: skip
    case.write_text(text)
    out = tmp_path / "out"
    assert main(["tune", str(case), "--out", str(out), "--jobs", "1"]) == 0
    line = (out / "thermal_block_tune.md").read_text().splitlines()[2]
    assert line == f"Case `{escape(str(case), 'markdown')}`, sampled runs at Ts = 1.0 s."
    assert line.count("`") == 2 and line.isascii()


def test_a_tune_stopped_in_its_validation_leaves_no_tuned_case(tmp_path: Path,
                                                               monkeypatch) -> None:  # fmt: skip
    """The tuned case file is validated as parsed and written with the report, in one
    transaction: Ctrl-C during the validation (after the search) left maglev_tuned.toml in
    --out beside the search state, a case file without its report. The state stays (for
    --resume), and a resumed run writes the whole set."""
    from darcgen.cli import tune as tune_cli

    def stopped(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    case = tmp_path / "thermal_block.toml"
    case.write_text((EXAMPLES / "thermal_block.toml").read_text().replace(
        "budget = 40", "budget = 1\nvalidation = 1"))  # fmt: skip
    out = tmp_path / "out"
    monkeypatch.setattr(tune_cli, "validate", stopped)
    with pytest.raises(KeyboardInterrupt):
        main(["tune", str(case), "--out", str(out), "--jobs", "1"])
    assert sorted(p.name for p in out.iterdir()) == ["thermal_block_tune_state.pkl"]
    monkeypatch.undo()
    assert main(["tune", str(case), "--out", str(out), "--jobs", "1", "--resume"]) == 0
    assert {"thermal_block_tuned.toml", "thermal_block_tune.md"} <= {p.name for p in out.iterdir()}


def test_the_order6_tuning_case_is_the_sampled_one_with_a_larger_design_model() -> None:
    """vcm_order6_tune.toml is vcm_sampled_tune.toml with [reduction].order = 6 (method.md
    section 22.10): the same units, scenario and search, and a design model of shape (6, 2, 1)
    that keeps the truth's third slow pair: its gain is within 1 % of the truth's up to
    1.4 rad/ms, where the order-4 model's is more than 5 % off."""
    four, six = (load_for_tuning(EXAMPLES / name)
                 for name in ("vcm_sampled_tune.toml", "vcm_order6_tune.toml"))  # fmt: skip
    assert (four.shape.n, four.shape.rho, four.shape.k) == (4, 2, 1)
    assert (six.shape.n, six.shape.rho, six.shape.k) == (6, 2, 1)
    assert six.case.simulation == four.case.simulation and six.case.tune == four.case.tune
    assert six.units == four.units
    assert (four.case.reduction, six.case.reduction) == ((4, "hankel"), (6, "hankel"))
    assert six.case.fastest_zero == four.case.fastest_zero

    def gain_error(model: Model) -> float:
        s = 1j * np.linspace(0.2, 1.4, 25)
        ratio = model.design(s) / model.truth(s)
        return float(np.max(np.abs(np.abs(ratio) - 1.0)))

    assert gain_error(six) < 0.01 and gain_error(four) > 0.05


def test_the_multirate_set_is_the_tuned_one_without_b2_and_beats_one_input_per_sample():
    """examples/cases/vcm_multirate.toml (method.md section 22.10) runs vcm_multirate_tune.toml's
    design at two inputs per sample, with b_2 not adapted as the shipped single-rate set; on the
    nominal truth and the first full-family members of the study it is more accurate than the
    shipped set at one input per sample."""
    from darcgen.study import vcm

    tuning = load_for_tuning(EXAMPLES / "vcm_multirate_tune.toml")
    shipped = vcm.sampled_model(vcm.SINGLE_RATE_CASE)
    multirate = vcm.sampled_model(EXAMPLES / "vcm_multirate.toml")
    assert multirate.shape == tuning.shape and multirate.units == tuning.units
    assert multirate.simulation() == tuning.simulation()
    assert multirate.simulation().multirate == 2 and shipped.simulation().multirate == 1
    gamma = multirate.shape.param_slices["gamma"]
    b_2 = multirate.shape.theta_names().index("b_2")
    assert multirate.P[gamma][b_2] == shipped.P[gamma][b_2] == 0.0
    study = vcm.Study.default()
    plants = [study.full] + [study.plant("full", i, vcm.DEFAULT_SEED) for i in range(6)]

    def e_m(model: Model) -> list[float]:
        ctl = build_controller(model.shape, model.case.name)
        out = []
        for plant in plants:
            res = run(model, vcm._in_case_units(model, plant), ctl=ctl)
            assert res.stable
            out.append(metrics(model, res)["e_M"])
        return out

    fast, slow = e_m(multirate), e_m(shipped)
    assert fast[0] < 0.7 * slow[0] and max(fast) < 0.8 * max(slow)

"""The case-file commands (darcgen.cli.design, simulate, montecarlo) through darcgen.cli.main."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import control
import pytest
from test_case import BASE, BASIS_EDITS, BASIS_TABLE, EXAMPLES, case_text

from darcgen.cases import load
from darcgen.cases.design import design_names
from darcgen.cases.runs import metrics, rk4_growth, run, warn_rk4_limit
from darcgen.cli import main
from darcgen.exceptions import DarcgenWarning
from darcgen.pipeline import build_controller


def write(tmp_path: Path, text: str, name: str = "t.toml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_design_writes_code_parameters_and_certificates(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["design", write(tmp_path, BASE), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "A0 Hurwitz" in printed and "minimum phase over box" in printed
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(design_names("t", identifier=False))
    record = json.loads((out / "t_params.json").read_text())
    assert record["shape"]["n"] == 2 and record["units"]["time"] == "s"
    assert "static const t_params T_PARAMS" in (out / "t_params.h").read_text()
    assert "static const t_float_params T_FLOAT_PARAMS" in (out / "t_float_params.h").read_text()


@pytest.mark.parametrize(("case", "units"), [
    ("maglev.toml", "zeros and poles in rad/s, b_m in mm/(mA s^2)"),
    ("../../darcgen/cases/vcm.toml", "zeros and poles in rad/ms, b_m in um/(V ms)"),
])  # fmt: skip
def test_the_certificates_say_their_units(tmp_path: Path, capsys, case: str, units: str) -> None:
    """The certificates' numbers are in the case's internal units (P's): printed and in the
    file, a last line says which (b_m per internal time to the relative degree)."""
    out = tmp_path / "out"
    assert main(["design", str(EXAMPLES / case), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    line = f"(internal units: {units}, gains as in [gains])"
    assert line in printed.splitlines()
    (certificates,) = out.glob("*_certificates.txt")
    assert certificates.read_text().splitlines()[-1] == line


def test_design_with_a_basis_writes_d_lambda_and_q(requires_cc: str, tmp_path: Path) -> None:
    """The params header carries D(s) (d_lambda) and compiles against the emitted header; the
    JSON says which q(t) firmware must feed, and b excludes sigma."""
    import subprocess

    out = tmp_path / "out"
    text = case_text(BASIS_EDITS, BASIS_TABLE)
    assert main(["design", write(tmp_path, text), "--out", str(out)]) == 0
    header = (out / "t_params.h").read_text()
    assert ".d_lambda = {0.5}," in header
    main_c = out / "main.c"
    main_c.write_text('#include "t_params.h"\nint main(void) { return T_PARAMS.d_lambda[0] '
                      "== 0.5 ? 0 : 1; }\n")  # fmt: skip
    subprocess.run([requires_cc, "-std=c99", "-Wall", "-Werror", "-o", str(out / "m"),
                    str(main_c)], check=True, cwd=out)  # fmt: skip
    subprocess.run([str(out / "m")], check=True)
    record = json.loads((out / "t_params.json").read_text())
    assert record["basis"]["q"][0] == {"kind": "constant", "omega": 0.0}
    assert record["basis"]["q"][1]["kind"] == "sin" and record["basis"]["t_on"] == 1.0
    assert len(record["design_model"]["b"]) == 1 and record["shape"]["p"] == 2


def test_without_out_each_case_command_writes_where_its_help_says(tmp_path: Path, monkeypatch,
                                                                  capsys) -> None:  # fmt: skip
    """--help named no default (the docs pass: the files appeared under ./generated/)."""
    case = write(tmp_path, BASE)
    monkeypatch.chdir(tmp_path)
    for command in ("design", "simulate"):
        assert main([command, "--help"]) == 0
        text = " ".join(capsys.readouterr().out.split())  # argparse wraps the help
        named = text.split("replaced as a whole (default ")[1].split(")")[0]
        assert main([command, case]) == 0
        assert Path(named.replace("<case name>", "t")).is_dir(), (command, named)


def test_invalid_case_writes_nothing(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    case = write(tmp_path, case_text({"r = [10.0, 10.0]": "r = [10.0, 10.0, 10.0]"}))
    assert main(["design", case, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == "error: t.toml: [gains].r: must have N = 2 entries, got 3\n"
    assert not out.exists()


def test_unwritable_output(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["design", write(tmp_path, BASE), "--out", str(blocker)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "not a directory" in err


def test_missing_case_file(tmp_path: Path, capsys) -> None:
    assert main(["simulate", str(tmp_path / "nope.toml")]) == 2
    assert capsys.readouterr().err.startswith("error: nope.toml: cannot read")


def test_simulate_writes_metrics_and_plot(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sim"
    assert main(["simulate", str(EXAMPLES / "stage.toml"), "--out", str(out)]) == 0
    record = json.loads((out / "stage_simulation.json").read_text())
    assert record["stable"] and record["metrics"]["e_M"] > 0
    assert (out / "stage_simulation.png").read_bytes().startswith(b"\x89PNG")
    assert "e_M = " in capsys.readouterr().out


def test_simulate_float_compares_the_float_build(requires_cc: str, tmp_path: Path,
                                                 capsys) -> None:  # fmt: skip
    """`darcgen simulate --float` on the firmware VCM case: the float C build's metrics, and
    their relative differences, which agree with the two runs done by hand."""
    from darcgen.cases import CASES_DIR, load

    out = tmp_path / "fw"
    case = CASES_DIR / "vcm_firmware.toml"
    assert main(["simulate", str(case), "--float", "--out", str(out)]) == 0
    record = json.loads((out / "vcm_firmware_simulation.json").read_text())["float"]
    model = load(case).build()
    single_ctl = build_controller(model.shape, model.case.name, float_build=True)
    double = metrics(model, run(model))
    single = metrics(model, run(model, ctl=single_ctl))
    for key in ("e_M", "L2_e", "L2_u"):
        assert record["metrics"][key] == single[key]
        assert record["relative_difference"][key] == pytest.approx(single[key] / double[key] - 1)
        assert abs(record["relative_difference"][key]) <= 0.01
    assert "float vs double: e_M " in capsys.readouterr().out


def test_a_continuous_float_run_is_compensated(requires_cc: str, tmp_path: Path) -> None:
    """The C loop of continuous mode adds each RK4 increment by compensated summation (method.md
    section 12), as the sampled loop's step does: on the QA pass's process plant run continuous
    for 6,000 steps, the float build's final error stays at 5e-6 of the 5 degC move (2.2e-4,
    1.1e-3 degC, with x += dx plain)."""
    text = (EXAMPLES / "process_heater.toml").read_text()
    edits = {"ts = ": None, "observer_poles = ": "observer_poles = [-3.0, -3.5, -4.0]",
             "f = ": "f = [1.0, 1.0, 1.0]", "gamma = ": "gamma = [0.0, 0.0, 0.0, 0.0]",
             "horizon = 40.0": "horizon = 60.0", "dt = 0.005": "dt = 0.01"}  # fmt: skip
    lines = []
    for line in text.splitlines():
        hit = next((k for k in edits if line.startswith(k)), None)
        if hit is None or edits[hit] is not None:
            lines.append(line if hit is None else edits[hit])
    out = tmp_path / "out"
    case = write(tmp_path, "\n".join(lines) + "\n", "process_heater.toml")
    assert main(["simulate", case, "--float", "--out", str(out)]) == 0
    record = json.loads((out / "process_heater_simulation.json").read_text())
    assert record["mode"] == "continuous"
    assert record["metrics"]["e_F"] < 1e-10  # double: rounding level either way
    assert record["float"]["metrics"]["e_F"] < 2e-5 * 5.0


def test_montecarlo_serial_equals_parallel(tmp_path: Path) -> None:
    case = write(tmp_path, case_text(append=""), "t.toml")
    runs = []
    for jobs in ("1", "2"):
        out = tmp_path / f"mc{jobs}"
        assert main(["montecarlo", case, "--samples", "3", "--jobs", jobs, "--out", str(out)]) == 0
        runs.append(json.loads((out / "t_montecarlo.json").read_text())["runs"])
    assert runs[0] == runs[1] and len(runs[0]) == 3


def test_montecarlo_float_check(requires_cc: str, tmp_path: Path) -> None:
    """--float adds each run's float C metrics; serial and parallel agree, and the summary's
    worst difference is the largest of the rows'."""
    case = write(tmp_path, case_text(append=""), "t.toml")
    records = []
    for jobs in ("1", "2"):
        out = tmp_path / f"mc{jobs}"
        assert main(["montecarlo", case, "--samples", "3", "--jobs", jobs, "--float",
                     "--out", str(out)]) == 0  # fmt: skip
        records.append(json.loads((out / "t_montecarlo.json").read_text()))
    assert records[0] == records[1]
    rows, worst = records[0]["runs"], records[0]["summary"]["float"]["worst_relative_difference"]
    diffs = [r["float"]["relative_difference"]["e_M"] for r in rows]
    assert all(r["float"]["metrics"]["e_M"] > 0 for r in rows)
    assert worst["e_M"] == max(abs(d) for d in diffs)


@pytest.mark.parametrize("args", [["--samples", "0"], ["--jobs", "0"], ["--samples", "x"]])
def test_montecarlo_bad_arguments(tmp_path: Path, capsys, args: list[str]) -> None:
    assert main(["montecarlo", write(tmp_path, BASE), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1


@pytest.mark.parametrize("command", ["design", "simulate", "montecarlo"])
def test_every_case_command_refuses_a_design_over_the_cost_limits_before_work(
        tmp_path: Path, capsys, monkeypatch, command: str) -> None:  # fmt: skip
    """The cost limit holds for a case file's shape as for the shape flags; --force lifts it."""
    import darcgen.shape

    monkeypatch.setattr(darcgen.shape, "MAX_SECONDS", 0.0)
    out = tmp_path / "out"
    case = write(tmp_path, BASE)
    assert main([command, case, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "--force" in err[0]
    assert not out.exists()
    if command == "design":
        assert main([command, case, "--out", str(out), "--force"]) == 0
        assert out.is_dir()


def test_design_with_fixed_gains_writes_the_short_law(tmp_path: Path, capsys) -> None:
    """[design].zero: the written C and NumPy leave kappa and g out (header line, guard, fewer
    operations); a case whose [gains] do not hold them at 0 is refused, nothing written."""
    out, plain = tmp_path / "out", tmp_path / "plain"
    fixed = case_text({"k = 0\n": 'k = 0\nzero = ["kappa", "g"]\n'})
    assert main(["design", write(tmp_path, fixed), "--out", str(out)]) == 0
    assert main(["design", write(tmp_path, BASE, "p.toml"), "--out", str(plain)]) == 0
    capsys.readouterr()
    c = (out / "t.c").read_text()
    assert "Gains fixed at 0 in the law: g, kappa" in c and "P->kappa[i] != 0" in c
    assert len(c) < len((plain / "p.c").read_text())
    bad = case_text({"k = 0\n": 'k = 0\nzero = ["kappa"]\n',
                     "kappa = [0.0, 0.0]": "kappa = [0.0, 0.1]"})  # fmt: skip
    assert main(["design", write(tmp_path, bad, "b.toml"), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "kappa must be 0" in err[0] and not (tmp_path / "b").exists()
    unknown = case_text({"k = 0\n": 'k = 0\nzero = ["gamma"]\n'})
    assert main(["design", write(tmp_path, unknown, "u.toml"), "--out", str(tmp_path / "u")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[design].zero" in err[0] and "gamma" in err[0]


def test_summary_names_a_reduction_without_an_error_bound(capsys) -> None:
    """flex_axis.toml: through its rigid body fastest_zero's removed part has no H-infinity
    norm; the summary still says the design model is a reduction (it read as the plant
    designed unreduced)."""
    from darcgen.cases import load
    from darcgen.cli.common import describe

    model = load(EXAMPLES / "flex_axis.toml").build()
    assert model.reduction_bound is None and model.shape.n == 4
    describe(model)
    assert ("plant of order 6, reduced to order 4 (no error bound: [reduction].fastest_zero "
            "removed a zero of a part on the axis); shape") in capsys.readouterr().out


# -- the sampled loop's [simulation] keys on the command line ------------------------------------

SAMPLED = case_text({"dt = 0.01": "dt = 0.01\nts = 0.02"})


def test_simulation_flags_run_the_case_as_if_the_file_had_the_keys(tmp_path: Path) -> None:
    """--ts --multirate --compute-delay --step-method give the run of the file with those keys
    written in, and the record names the flags beside the file."""
    flags = ["--ts", "0.04", "--multirate", "2", "--compute-delay", "0.005", "--step-method",
             "exact"]  # fmt: skip
    edited = case_text({"dt = 0.01": "dt = 0.01\nts = 0.04\nmultirate = 2\ncompute_delay = 0.005"
                                     '\nstep_method = "exact"'})  # fmt: skip
    records = []
    for i, (text, extra) in enumerate(((SAMPLED, flags), (edited, []), (SAMPLED, []))):
        (tmp_path / str(i)).mkdir()
        out = tmp_path / str(i) / "out"
        assert main(["simulate", write(tmp_path / str(i), text), "--out", str(out), *extra]) == 0
        records.append(json.loads((out / "t_simulation.json").read_text()))
    flagged, written, plain = records
    assert flagged["metrics"] == written["metrics"] != plain["metrics"]
    assert flagged["case"] == "t.toml (with --ts 0.04 --compute-delay 0.005 --multirate 2 " \
                              "--step-method exact)" and written["case"] == "t.toml"


@pytest.mark.parametrize(("args", "message"), [
    (["--multirate", "17"], "t.toml (with --multirate 17): [simulation].multirate: must be <= 16"),
    (["--step-method", "euler"], "[simulation].step_method: unknown value 'euler'"),
    (["--ts", "nan"], "t.toml (with --ts nan): [simulation].ts: must be finite"),
    (["--ts", "abc"], "argument --ts: invalid float value: 'abc'"),
])  # fmt: skip
def test_a_bad_simulation_flag_is_one_error_line(tmp_path: Path, capsys, args, message) -> None:
    out = tmp_path / "out"
    assert main(["simulate", write(tmp_path, SAMPLED), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]
    assert not out.exists()


def test_multirate_on_a_continuous_case_names_the_rule(tmp_path: Path, capsys) -> None:
    assert main(["design", write(tmp_path, BASE), "--multirate", "2"]) == 2
    assert "[simulation].multirate: needs mode = 'sampled'" in capsys.readouterr().err
    continuous = write(tmp_path, SAMPLED.replace("ts = 0.02", "ts = 0.02\nmode = 'continuous'"))
    assert main(["simulate", continuous, "--out", str(tmp_path / "c")]) == 0
    assert json.loads((tmp_path / "c" / "t_simulation.json").read_text())["mode"] == "continuous"
    assert main(["simulate", continuous, "--out", str(tmp_path / "s"), "--mode", "sampled"]) == 0
    assert json.loads((tmp_path / "s" / "t_simulation.json").read_text())["mode"] == "sampled"


def test_an_observer_pole_outside_rk4s_region_is_one_warning_line_and_true(
        tmp_path: Path, capsys) -> None:  # fmt: skip
    """The maglev's observer poles moved to -3000 and -3400 rad/s at Ts = 1 ms: |p| Ts = 3.4 is
    beyond RK4's stability limit (2.785 on the real axis), so the K-filters of _step_rk4 grow by
    |R| = 2.4 per sample whatever the law does. simulate says so in one warning line, and the
    run does diverge. Not warned: the exact step (it advances the filters exactly; these gains
    need not hold there), and poles just inside the region (|p| Ts = 2.7)."""
    text = (EXAMPLES / "maglev.toml").read_text()
    assert "observer_poles = [-336.645, -389.618]" in text
    fast = write(tmp_path, text.replace("observer_poles = [-336.645, -389.618]",
                                        "observer_poles = [-3000.0, -3400.0]"), "maglev.toml")
    assert main(["simulate", fast, "--out", str(tmp_path / "rk4")]) == 1  # diverged
    err = capsys.readouterr().err.splitlines()
    assert err == [err[0]] and err[0].startswith("warning: maglev.toml: observer pole -3400 "
                                                 "rad/s is outside RK4's stability region at "
                                                 "h = Ts / multirate = 0.001 s (|p| h = 3.4, "
                                                 "growth 2.4 per step)")  # fmt: skip
    assert 'below |p| = 2.78 / h = 2780 rad/s, or use step_method = "exact"' in err[0]
    main(["simulate", fast, "--out", str(tmp_path / "exact"), "--step-method", "exact"])
    assert "warning" not in capsys.readouterr().err
    inside = write(tmp_path, text.replace("observer_poles = [-336.645, -389.618]",
                                          "observer_poles = [-2600.0, -2700.0]"), "inside.toml")
    main(["simulate", inside, "--out", str(tmp_path / "inside")])
    assert "warning" not in capsys.readouterr().err


def test_rk4_growth_and_a_truth_pole_outside_its_region_in_continuous_mode() -> None:
    """|R(z)| is RK4's amplification (1 at z = 0, e^z to fourth order, 1 at z = -2.7853); in
    continuous mode the truth plant's poles are stepped at dt too, and one too fast for dt is
    named with the fix (a smaller dt)."""
    assert rk4_growth(0.0) == 1.0 and rk4_growth(-0.01) == pytest.approx(math.exp(-0.01), rel=1e-10)
    assert rk4_growth(-2.78) < 1.0 < rk4_growth(-2.79)
    model = load(EXAMPLES / "maglev.toml").build().with_simulation(mode="continuous", dt=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_rk4_limit(model)  # observer |p| dt = 0.39, truth 0.044: inside
    fast = dataclasses.replace(model, truth=control.ss(model.truth)
                               * control.ss(control.tf([1e4], [1.0, 1e4])))  # fmt: skip
    with pytest.warns(DarcgenWarning, match=r"truth plant pole -1e\+04 rad/s is outside "
                      r"RK4's stability region at h = dt = 0\.001 s .*make \[simulation\]\.dt "
                      "smaller"):  # fmt: skip
        warn_rk4_limit(fast)


def test_a_sampled_loop_b_m_ties_above_the_rate_is_one_warning_line(tmp_path: Path,
                                                                    capsys) -> None:  # fmt: skip
    """The maglev example written with its current in A has b_0 = 24525 /s^2: b_m Ts = 24.5 at
    1 kHz, the error loop 24 times the sampling rate. Its run diverges in 7 samples, and
    simulate and design say why in one ``warning:`` line (only tune did, as a Python
    ``file:line: UserWarning``); in the shipped mA (b_m Ts = 0.025) there is no warning."""
    text = (EXAMPLES / "maglev.toml").read_text()
    in_amperes = write(tmp_path, text.replace('internal_input = "mA"', ""), "maglev.toml")
    assert main(["simulate", in_amperes, "--out", str(tmp_path / "a")]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err == [err[0]] and err[0].startswith("warning: maglev.toml: b_m = 2.452e+04 in "
                                                 "internal units")  # fmt: skip
    assert "b_m Ts = 24.5: the sampled loop may have no stable gains" in err[0]
    assert main(["design", in_amperes, "--out", str(tmp_path / "d")]) == 0
    assert capsys.readouterr().err.startswith("warning: maglev.toml: b_m = 2.452e+04")
    assert main(["simulate", str(EXAMPLES / "maglev.toml"), "--out", str(tmp_path / "ma")]) == 0
    assert capsys.readouterr().err == ""


def test_summary_line_names_each_internal_unit(tmp_path: Path, capsys) -> None:
    """A speed loop's output unit holds a '/': the summary line said 'internal units s/m/s/V',
    which does not say which unit is which (the QA pass's conveyor in m/s and %)."""
    text = case_text({'output = "um"': 'output = "m/s"'})
    assert main(["design", write(tmp_path, text), "--out", str(tmp_path / "out")]) == 0
    assert "; internal units time s, output m/s, input V\n" in capsys.readouterr().out


def test_simulate_says_why_a_stable_run_has_no_settling_time(tmp_path: Path, capsys) -> None:
    """'settling_time = - s' was all simulate printed, for a run that left the band and for a
    case that measures none (the QA pass's conveyor: its step's move ended at 10.5 s, after
    the ripple's onset at 8 s); a line says which."""
    cases = {"late": "\n[disturbance]\nt_on = 1.5\nconstant = 0.001\n",
             "narrow": "\n[metrics]\nsettle_band = 1e-12\n"}
    said = {}
    for label, append in cases.items():
        path = write(tmp_path, case_text(append=append))
        assert main(["simulate", path, "--out", str(tmp_path / label)]) == 0
        said[label] = [line for line in capsys.readouterr().out.splitlines()
                       if line.startswith("  settling_time -")]  # fmt: skip
    assert said == {
        "late": ["  settling_time -: not measured, the move ends at 2 s, after the [disturbance] "
                 "switches on or the run ends (1.5 s)"],
        "narrow": ["  settling_time -: |e| did not stay within the settling band after the "
                   "move's end at 2 s ([metrics].settle_band)"]}

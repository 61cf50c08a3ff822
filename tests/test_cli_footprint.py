"""``darcgen footprint``: what it prints is what darcgen.build.footprint measures, the [firmware]
table makes it a pass (exit 0) or a fail (exit 1) against budget * Ts * clock, and a missing tool
or a bad table is one ``error:`` line (exit 2)."""

from __future__ import annotations

import importlib.util
import re
from dataclasses import replace

import pytest
from test_case import BASE

from darcgen.build.driver import sample_inputs
from darcgen.build.footprint import TARGETS, footprint
from darcgen.cases import load, parse
from darcgen.cases.schema import CASES_DIR
from darcgen.cli import footprint as cli_footprint
from darcgen.cli.main import main
from darcgen.design import derive
from darcgen.emit import render
from darcgen.exceptions import CaseError
from darcgen.shape import Shape

#: test_case's small case (n = rho = 2, k = 0: N = 2), sampled at Ts = 100 us: fast to measure.
CASE = BASE.replace("dt = 0.01\n", "dt = 0.01\nts = 1e-4\n")
assert "ts = 1e-4" in CASE

_MEASURED = re.compile(r"cycles of one _step(?:_rk4)?(?:_compensated)?: (\d+) measured .*?, "
                       r"(\d+) static")


@pytest.fixture(scope="module")
def emulator(requires_arm) -> None:
    """Skip unless the cross compiler (requires_arm) and the emulator's modules are installed."""
    for module in cli_footprint.MODULES:
        if importlib.util.find_spec(module) is None:
            pytest.skip(f"{module} is not installed")


def _case(tmp_path, firmware: str, name: str = "tiny.toml", text: str = CASE):
    path = tmp_path / name
    path.write_text(text + firmware)
    return path


def test_shape_flags_print_what_the_library_measures(emulator, capsys):
    shape = Shape(2, 1, 1)
    assert main(["footprint", "--order", "2", "--rel-degree", "1", "--target", "cortex-m7"]) == 0
    out = capsys.readouterr().out
    name = f"darc_{shape.tag}_float"
    fp = footprint(render(derive(shape), name, "c", float_build=True), name, shape, "cortex-m7")
    assert f"{name} on cortex-m7" in out
    assert f".text {fp.text} B, .rodata {fp.rodata} B" in out
    assert f"stack of _step: {fp.stack} B ({name}_step " in out
    assert _MEASURED.search(out).groups() == (str(fp.cycles_measured), str(fp.cycles_static))
    assert f"{fp.cycles_measured / 400e6 * 1e6:.2f} us per call at 400 MHz" in out


@pytest.mark.parametrize(("method", "function"), [("rk4", "_step_rk4_compensated"),
                                                   ("exact", "_step_compensated")])
def test_a_case_measures_the_step_its_simulations_run(emulator, tmp_path, capsys, method,
                                                      function):  # fmt: skip
    """The budget judges the C a float firmware must call for the case's results, the
    compensated step its simulations run: ``_step_rk4_compensated`` for step_method "rk4"
    (the default), ``_step_compensated`` for "exact"; the figures are the library's, and the
    plain steps' are printed beside them."""
    text = CASE.replace("ts = 1e-4\n", f"ts = 1e-4\nstep_method = '{method}'\n")
    assert main(["footprint", str(_case(tmp_path, "[firmware]\nbudget = 1.0\n", text=text))]) == 0
    out = capsys.readouterr().out
    model = load(tmp_path / "tiny.toml").build()
    name = f"{model.case.name}_float"
    files = render(derive(model.shape), name, "c", float_build=True)
    sample = sample_inputs(model.shape, 1)[1][0]
    at_ts = replace(sample, dt=model.simulation().ts)
    fp = footprint(files, name, model.shape, P=model.P, case=at_ts, method=method,
                   compensated=True)  # fmt: skip
    assert fp.function == f"{name}{function}"
    assert f"cycles of one {function}: {fp.cycles_measured} measured" in out
    assert f"stack of {function}: {fp.stack} B ({name}{function} " in out
    assert f"float firmware calls {name}{function}, the compensated step" in out
    assert (f"every step, cycles measured: _step {fp.calls['step'].cycles}, _step_compensated "
            f"{fp.calls['step_compensated'].cycles}, _step_rk4 "
            f"{fp.calls['step_rk4'].cycles}, ") in out  # fmt: skip
    assert f"fits: {fp.cycles_measured} cycles" in out
    assert fp.cycles_measured == fp.calls[function.removeprefix("_")].cycles


def test_firmware_table_passes_and_fails_against_its_budget(emulator, tmp_path, capsys):
    # Ts = 100 us at 168 MHz: 16,800 cycles; the whole sample holds the tiny design's _step,
    # a thousandth of it does not
    assert main(["footprint", str(_case(tmp_path, "[firmware]\nbudget = 1.0\n"))]) == 0
    out = capsys.readouterr().out
    cycles = int(_MEASURED.search(out).group(1))
    assert cycles < 16_800
    assert (f"fits: {cycles} cycles <= budget 16800 cycles (100% of Ts = 100 us at 168 MHz, "
            "cortex-m4f)") in out  # fmt: skip
    table = "[firmware]\ntarget = 'cortex-m4f'\nclock_hz = 100e6\nbudget = 0.001\n"
    assert main(["footprint", str(_case(tmp_path, table))]) == 1
    out = capsys.readouterr().out
    assert int(_MEASURED.search(out).group(1)) == cycles  # the same build, the same inputs
    assert out.rstrip().endswith(f"does not fit: {cycles} cycles > budget 10 cycles "
                                 "(0.1% of Ts = 100 us at 100 MHz, cortex-m4f)")  # fmt: skip


def test_multirate_measures_the_step_at_ts_over_m_against_its_share(emulator, tmp_path,
                                                                   capsys):  # fmt: skip
    """multirate = 2: the step measured is the one at Ts / 2, and the budget of the sample
    is shared by its two steps."""
    text = CASE.replace("ts = 1e-4\n", "ts = 1e-4\nmultirate = 2\nstep_method = 'exact'\n")
    assert main(["footprint", str(_case(tmp_path, "[firmware]\nbudget = 1.0\n", text=text))]) == 0
    out = capsys.readouterr().out
    model = load(tmp_path / "tiny.toml").build()
    name = f"{model.case.name}_float"
    files = render(derive(model.shape), name, "c", float_build=True)
    half = replace(sample_inputs(model.shape, 1)[1][0], dt=model.simulation().ts / 2)
    fp = footprint(files, name, model.shape, P=model.P, case=half, method="exact",
                   compensated=True)  # fmt: skip
    assert (f"fits: {fp.cycles_measured} cycles <= budget 8400 cycles (100% of Ts = 100 us, "
            "shared by 2 steps at 168 MHz, cortex-m4f)") in out  # fmt: skip


@pytest.mark.parametrize(("missing", "needs"), [
    ("arm-none-eabi-gcc", "footprint needs arm-none-eabi-gcc: install it"),
    ("unicorn", "footprint needs unicorn: pip install 'darcgen[firmware]'"),
])  # fmt: skip
def test_a_missing_tool_is_one_error_line(missing, needs, monkeypatch, capsys):
    if missing == "unicorn":
        find_spec = importlib.util.find_spec
        monkeypatch.setattr(importlib.util, "find_spec",
                            lambda m, *a: None if m == "unicorn" else find_spec(m, *a))
        monkeypatch.setattr(cli_footprint, "find_arm_cc", lambda: "/usr/bin/arm-none-eabi-gcc")
    else:
        monkeypatch.setattr(cli_footprint, "find_arm_cc", lambda: None)
    assert main(["footprint", "--order", "2", "--rel-degree", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {needs}")


def test_a_case_without_a_sample_is_one_error_line(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(cli_footprint, "_check_tools", lambda: None)
    path = _case(tmp_path, "", text=CASE.replace("ts = 1e-4\n", ""))
    assert main(["footprint", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("error: tiny.toml: [simulation].ts: footprint measures one sample")


def test_neither_or_both_of_case_and_shape_is_a_usage_error(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(cli_footprint, "_check_tools", lambda: None)
    assert main(["footprint"]) == 2
    assert "give a case file or --order and --rel-degree" in capsys.readouterr().err
    assert main(["footprint", str(_case(tmp_path, "")), "--order", "2", "--rel-degree", "2"]) == 2
    assert "not both" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--dynamic-order", "--disturbance-basis", "--disturbance-degree"])
def test_every_shape_flag_beside_a_case_is_a_usage_error(flag, monkeypatch, capsys, tmp_path):
    """The case fixes its design: --dynamic-order 0 beside a k = 1 case measured the case's
    k = 1 step without a word."""
    monkeypatch.setattr(cli_footprint, "_check_tools", lambda: None)
    assert main(["footprint", str(_case(tmp_path, "")), flag, "0"]) == 2
    assert f"not both ({flag})" in capsys.readouterr().err


def test_firmware_table_is_validated():
    fw = parse(CASE + "[firmware]\nbudget = 0.5\n", "t.toml").firmware
    assert (fw.target, fw.clock_hz, fw.budget) == ("cortex-m4f", TARGETS["cortex-m4f"].clock_hz,
                                                   0.5)  # fmt: skip
    assert fw.budget_cycles == pytest.approx(0.5 * 1e-4 * 168e6, rel=1e-12)
    shared = parse(CASE.replace("ts = 1e-4\n", "ts = 1e-4\nmultirate = 4\n")
                   + "[firmware]\nbudget = 0.5\n", "t.toml").firmware  # fmt: skip
    assert shared.budget_cycles == pytest.approx(fw.budget_cycles / 4, rel=1e-12)
    assert parse(CASE, "t.toml").firmware is None
    for table, rule in [
        ("budget = 1.5", r"\[firmware\].budget: is the fraction of a sample .* must be <= 1"),
        ("budget = 0", r"\[firmware\].budget: must be > 0"),
        ("", r"\[firmware\].budget: is required"),
        ("budget = 0.5\ntarget = 'cortex-m4'", r"\[firmware\].target: unknown value 'cortex-m4' "
                                               r"\(did you mean 'cortex-m4f'\?\)"),
        ("budget = 0.5\nclock = 1e8", r"\[firmware\].clock: unknown key"),
    ]:  # fmt: skip
        with pytest.raises(CaseError, match=rule):
            parse(CASE + "[firmware]\n" + table + "\n", "t.toml")
    with pytest.raises(CaseError, match=r"\[firmware\]: needs the sampling period"):
        parse(CASE.replace("ts = 1e-4\n", "") + "[firmware]\nbudget = 0.5\n", "t.toml")


def test_shipped_firmware_case_has_the_interrupt_budget():
    """168 MHz, a quarter of the 25 us sample: the 1,050 cycles of issue 12's acceptance."""
    fw = load(CASES_DIR / "vcm_firmware.toml").firmware
    assert (fw.target, fw.clock_hz, fw.ts_seconds) == ("cortex-m4f", 168e6, pytest.approx(25e-6))
    assert fw.budget_cycles == pytest.approx(1050)


def test_zero_flag_measures_the_short_law(emulator, capsys):
    """--zero kappa,g: the law without those terms, measured at a P that holds them at 0."""
    shape = Shape(2, 1, 1)
    assert main(["footprint", "--order", "2", "--rel-degree", "1", "--zero", "kappa,g"]) == 0
    out = capsys.readouterr().out
    name = f"darc_{shape.tag}_float"
    full = footprint(render(derive(shape), name, "c", float_build=True), name, shape)
    assert int(_MEASURED.search(out).group(1)) < full.cycles_measured


def test_simulation_flags_measure_the_case_as_if_the_file_had_them(emulator, tmp_path, capsys):
    """``footprint CASE --multirate 2 --step-method exact`` prints what the case with those keys
    written in prints; beside the shape flags they are one error line (no case to change)."""
    written = CASE.replace("ts = 1e-4\n", "ts = 1e-4\nmultirate = 2\nstep_method = 'exact'\n")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    table = "[firmware]\nbudget = 1.0\n"
    assert main(["footprint", str(_case(tmp_path / "a", table, text=written))]) == 0
    expected = capsys.readouterr().out
    flagged = ["--multirate", "2", "--step-method", "exact"]
    assert main(["footprint", str(_case(tmp_path / "b", table)), *flagged]) == 0
    assert capsys.readouterr().out == expected
    assert main(["footprint", "--order", "2", "--rel-degree", "1", "--ts", "1e-5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --ts belongs to a case's sampled loop: give the case file whose loop "
                   "it changes"]

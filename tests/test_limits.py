"""Limits checked before work, one ``error:`` line for each input that once gave a traceback or
hung (issue 10, defects 6 and 7), and the cost estimate that refuses huge generations."""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import subprocess
import sys
import types
import warnings
from pathlib import Path

import pytest
from test_case import BASE, case_text

from darcgen.analysis.references import MAX_PREFILTER_ORDER, RestToRest, prefiltered_step
from darcgen.cases import load
from darcgen.cases.schema import (
    MAX_CASE_BYTES,
    MAX_ENTRIES,
    MAX_INTEGER,
    MAX_MAGNITUDE,
    MAX_NESTING,
    MAX_PLANT_ORDER,
)
from darcgen.cli import main
from darcgen.design import derive
from darcgen.exceptions import CaseError, ParameterError, ShapeError
from darcgen.shape import MAX_BASIS, MAX_C_BYTES, MAX_SECONDS, Shape

BIG = "1" + "0" * 400
DEEP = "[" * 5000 + "]" * 5000
STEP = 'kind = "step"\nheight = 1.0\nprefilter_order = {order}\nbandwidth = {bandwidth}'
MOVE = 'kind = "min_jerk"\nheight = 1.0\ntime = 2.0'
cli_main = importlib.import_module("darcgen.cli.main")  # the module (darcgen.cli.main is main())


def run_cli(args: list[str]) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main(args)
    return rc, stdout.getvalue(), stderr.getvalue()


def assert_one_error(args: list[str], out: Path, *fragments: str) -> str:
    rc, _, err = run_cli(args)
    assert rc == 2 and err.startswith("error: ") and err.count("\n") == 1, (rc, err[:400])
    for fragment in fragments:
        assert fragment in err, err
    assert not out.exists()
    return err


#: (label, case text, words the error line must have), each once a traceback or a hang.
CASE_DEFECTS = [
    ("400-digit number", case_text({"height = 1.0": f"height = {BIG}"}), "401-digit integer"),
    ("400-digit seed", case_text(append=f"seed = {BIG}\n"), f"<= {MAX_INTEGER}"),
    ("5000-deep array", case_text(append=f"[disturbance]\nt_on = 0.0\ncos_terms = {DEEP}\n"),
     f"MAX_NESTING = {MAX_NESTING}"),
    ("1e5 coefficients", case_text({"poles = [[-1.0, 2.0]]\ngain = 5.0":
                                    f"num = [{', '.join(['1.0'] * 100_000)}]\nden = [1.0, 1.0]"}),
     f"at most {MAX_ENTRIES} entries"),
    ("5000 plant poles", case_text({"poles = [[-1.0, 2.0]]":
                                    f"poles = [{', '.join(['-1.0'] * 5000)}]"}),
     f"at most {MAX_PLANT_ORDER} entries"),
    ("prefilter order 200", case_text({MOVE: STEP.format(order=200, bandwidth=10.0)}),
     f"<= {MAX_PREFILTER_ORDER}"),
    ("bandwidth 1e308", case_text({MOVE: STEP.format(order=3, bandwidth=1e308)}),
     f"{MAX_MAGNITUDE:g} in magnitude"),
    ("bandwidth^order overflows", case_text({MOVE: STEP.format(order=20, bandwidth=1e10)}),
     "bandwidth^prefilter_order"),
    ("min_jerk time 1e300", case_text({"time = 2.0": "time = 1e300"}), "in magnitude"),
    ("w_scale 1e308", case_text({"w_scale = 1.0": "w_scale = 1e308"}), "[gains].w_scale"),
    ("poles as 41 pairs", case_text({"poles = [[-1.0, 2.0]]": "poles = [" + ", ".join(
        ["[-1.0, 1.0]"] * 21) + "]"}), f"order 42; at most MAX_PLANT_ORDER = {MAX_PLANT_ORDER}"),
]  # fmt: skip


@pytest.mark.parametrize("label, text, fragment", CASE_DEFECTS, ids=[c[0] for c in CASE_DEFECTS])
def test_case_defect_is_one_error_line(tmp_path, label, text, fragment):
    case = tmp_path / "c.toml"
    case.write_text(text)
    assert_one_error(["simulate", str(case), "--out", str(tmp_path / "out")], tmp_path / "out",
                     "c.toml: ", fragment)  # fmt: skip


def test_extends_with_nul_or_deep_base_is_one_error_line(tmp_path):
    (tmp_path / "deep.toml").write_text(f"x = {DEEP}\n")
    for base, fragment in (("a\\u0000b", "NUL"), ("deep.toml", "MAX_NESTING")):
        case = tmp_path / "c.toml"
        case.write_text(f'[case]\nextends = "{base}"\n' + BASE)
        assert_one_error(["design", str(case), "--out", str(tmp_path / "out")],
                         tmp_path / "out", fragment)  # fmt: skip


@pytest.mark.parametrize("path, fragment", [
    ("/dev/zero", "is not a regular file"), ("/dev/urandom", "is not a regular file"),
    ("/dev/null", "is not a regular file"), ("/", "Is a directory")])  # fmt: skip
def test_special_files_are_refused_before_reading(tmp_path, path, fragment):
    if not os.path.exists(path):
        pytest.skip(f"{path} does not exist here")
    assert_one_error(["simulate", path, "--out", str(tmp_path / "out")], tmp_path / "out",
                     fragment)  # fmt: skip


def test_fifo_is_refused_without_waiting_for_a_writer(tmp_path):
    fifo = tmp_path / "case.toml"
    os.mkfifo(fifo)
    code = "from darcgen.cases import load; load(__import__('sys').argv[1])"
    done = subprocess.run([sys.executable, "-c", code, str(fifo)], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert "is not a regular file" in done.stderr


def test_case_size_limit_is_exact(tmp_path):
    case = tmp_path / "c.toml"
    pad = MAX_CASE_BYTES - len(BASE.encode()) - 2
    case.write_text(BASE + "#" + "x" * pad + "\n")
    assert case.stat().st_size == MAX_CASE_BYTES
    assert load(case).name == "c"
    case.write_text(BASE + "#" + "x" * (pad + 1) + "\n")
    with pytest.raises(CaseError, match=f"has at most MAX_CASE_BYTES = {MAX_CASE_BYTES}"):
        load(case)


def test_nesting_limit_is_exact(tmp_path):
    case = tmp_path / "c.toml"
    allowed = "[" * MAX_NESTING + "]" * MAX_NESTING
    case.write_text(case_text(append=f"[disturbance]\nt_on = 0.0\ncos_terms = {allowed}\n"))
    with pytest.raises(CaseError, match=r"cos_terms\[0\]: must be an \[a, b\] pair"):
        load(case)  # past the nesting check: the pair rule speaks
    case.write_text(case_text(append=f"[disturbance]\nt_on = 0.0\ncos_terms = [{allowed}]\n"))
    with pytest.raises(CaseError, match="MAX_NESTING"):
        load(case)


# -- command-line flags ------------------------------------------------------------------------


@pytest.mark.parametrize("args, fragment", [
    (["vcm", "--seed", "-1"], "--seed: must be an integer in 0.."),
    (["vcm", "--samples", "0"], "--samples: must be an integer in 1..100000, got 0"),
    (["vcm", "--workers", "0"], "--workers: must be an integer >= 1, got 0"),
    (["vcm", "--seed", "1" * 5000], "--seed: must be an integer"),
    (["--order", "2", "--rel-degree", "1", "--name", "_"], "reserved C identifiers"),
    (["--order", "4", "--rel-degree", "1", "--disturbance-basis", "100000"],
     f"MAX_BASIS = {MAX_BASIS}"),
    (["--order", "10", "--rel-degree", "1"], "(10, 1, 9, 0, 0) is predicted to cost"),
    (["show", "--order", "10", "--rel-degree", "2"], "add --force"),
])  # fmt: skip
def test_flag_defect_is_one_error_line(tmp_path, args, fragment):
    out = tmp_path / "out"
    assert_one_error([*args, "--out", str(out)] if args[0] != "show" else args, out, fragment)


def test_closed_stdout_ends_quietly_with_141(tmp_path):
    read, write = os.pipe()
    os.close(read)  # every write to stdout fails with EPIPE
    try:
        done = subprocess.run([sys.executable, "-m", "darcgen", "show", "--order", "2",
                               "--rel-degree", "1"], stdout=write, stderr=subprocess.PIPE,
                              text=True, timeout=300)  # fmt: skip
    finally:
        os.close(write)
    assert (done.returncode, done.stderr) == (cli_main.EXIT_BROKEN_PIPE, "")


def _fake_command(monkeypatch, run) -> None:
    module = types.ModuleType("fake_command")
    module.configure = lambda parser: None
    module.run = run
    monkeypatch.setitem(sys.modules, "fake_command", module)
    monkeypatch.setitem(cli_main.COMMANDS, "fake", cli_main.Command("fake", "fake_command"))


def test_warnings_before_an_error_are_dropped_after_a_success_shown(monkeypatch):
    def failing(options):
        warnings.warn("overflow encountered in multiply", RuntimeWarning, stacklevel=1)
        raise ParameterError("parameter w has a non-finite entry")

    _fake_command(monkeypatch, failing)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        rc, _, err = run_cli(["fake"])
    assert (rc, err) == (2, "error: parameter w has a non-finite entry\n")

    def succeeding(options):
        warnings.warn("a warning worth seeing", RuntimeWarning, stacklevel=1)
        return 0

    _fake_command(monkeypatch, succeeding)
    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("always")
        assert run_cli(["fake"])[0] == 0
    assert [str(w.message) for w in shown] == ["a warning worth seeing"]


# -- the cost estimate -------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(4, 1, 3), (6, 2, 4)])
def test_cost_estimate_matches_the_calibration_shapes(shape):
    """The shapes shape.py's comment quotes: within 15 % of their derivation's law."""
    s = Shape(*shape)
    assert s.cost().ops == pytest.approx(derive(s).op_count("law"), rel=0.15)


def test_cost_estimate_matches_the_order_10_generation():
    cost = Shape(10, 1, 9).cost()
    assert cost.seconds == pytest.approx(818, rel=0.01)
    assert cost.c_bytes == pytest.approx(60e6, rel=0.01)


@pytest.mark.parametrize("shape", [(3, 1, 2), (4, 1, 1, 2, 1)])
def test_cost_estimate_predicts_a_fresh_derivation(shape):
    s = Shape(*shape)
    assert derive(s).op_count("law") == pytest.approx(s.cost().ops, rel=0.2)


def test_cost_limit_refuses_unless_forced():
    big = Shape(10, 1, 9)
    with pytest.raises(ShapeError, match=r"MAX_SECONDS = 120 s or MAX_C_BYTES = 16 MB; lower k "):
        big.check_cost()
    assert big.check_cost(force=True) == big.cost()
    with pytest.raises(ShapeError, match=r"MB; lower n, or add --force$"):
        Shape(10, 10, 0).check_cost()  # k = 0 already: only n can go down
    default = Shape(4, 1, 3).check_cost()  # the study's full-order design passes
    assert default.seconds < MAX_SECONDS and default.c_bytes < MAX_C_BYTES


def test_basis_limit_is_exact():
    assert Shape(4, 1, 0, MAX_BASIS, 0).p == MAX_BASIS
    with pytest.raises(ShapeError, match="MAX_BASIS"):
        Shape(4, 1, 0, MAX_BASIS + 1, 0)


# -- references: range checks for API callers and unit-converted cases -------------------------


def test_reference_ranges():
    with pytest.raises(ParameterError, match="MAX_PREFILTER_ORDER"):
        prefiltered_step(1.0, 0.0, MAX_PREFILTER_ORDER + 1, 1.0, 3)
    with pytest.raises(ParameterError, match="bandwidth\\^order = 1e\\+200\\^3 overflows"):
        prefiltered_step(1.0, 0.0, 3, 1e200, 3)
    with pytest.raises(ParameterError, match="y_f must be a finite number"):
        RestToRest(float("nan"), 1.0, 3)
    with pytest.raises(ParameterError, match=r"y_r\^\(4\) = y_f / t_f\^4"):
        RestToRest(1.0, 1e-100, 3).derivatives([0.5], 4)
    far = RestToRest(2.0, 1e200, 3).derivatives([1e200], 4)  # t_f^4 overflows, y_r^(4) is 0
    assert far[0, 0] == 2.0 and not far[1:].any()

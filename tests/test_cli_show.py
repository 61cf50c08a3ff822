"""``darcgen show CASE``: the equations of a case file's design, as the shape flags give them
for the same shape and gains fixed at 0; a case with flags that contradict it is refused."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_case import BASIS_EDITS, BASIS_TABLE, case_text

from darcgen.cli import main

#: BASE (n = rho = 2, k = 0) with kappa and g fixed at 0, which its [gains] give as 0.
FIXED = case_text({"k = 0\n": 'k = 0\nzero = ["kappa", "g"]\n'})
FLAGS = ["--order", "2", "--rel-degree", "2", "--dynamic-order", "0", "--zero", "g,kappa"]


def _case(tmp_path: Path, text: str, name: str = "t.toml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _printed(capsys, argv: list[str]) -> str:
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    return captured.out


def _error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert captured.out == "" and len(lines) == 1 and lines[0].startswith("error: "), captured
    return lines[0]


@pytest.mark.parametrize("extra", [[], ["--step", "2"], ["--latex"]])
def test_case_prints_what_the_flags_print(tmp_path: Path, capsys, extra: list[str]) -> None:
    case = _case(tmp_path, FIXED)
    text = _printed(capsys, ["show", case, *extra])
    assert text == _printed(capsys, ["show", *FLAGS, *extra])
    assert "(n, rho, k, p, l) = (2, 2, 0, 0, 0)" in text and "gains fixed at 0: g, kappa" in text
    assert text != _printed(capsys, ["show", *FLAGS[:-2], *extra])  # the zero list matters


def test_case_with_a_basis_shows_p_and_l(tmp_path: Path, capsys) -> None:
    case = _case(tmp_path, case_text(BASIS_EDITS, BASIS_TABLE))
    text = _printed(capsys, ["show", case, "--step", "1"])
    flags = ["--order", "2", "--rel-degree", "2", "--dynamic-order", "0",
             "--disturbance-basis", "2", "--disturbance-degree", "0", "--step", "1"]  # fmt: skip
    assert text == _printed(capsys, ["show", *flags])
    assert "(n, rho, k, p, l) = (2, 2, 0, 2, 0)" in text


def test_flags_that_agree_with_the_case_are_accepted(tmp_path: Path, capsys) -> None:
    case = _case(tmp_path, FIXED)
    assert _printed(capsys, ["show", case, *FLAGS]) == _printed(capsys, ["show", case])


@pytest.mark.parametrize(("flags", "named"), [
    (["--order", "3"], "--order 3 (the case: n = 2)"),
    (["--dynamic-order", "1"], "--dynamic-order 1 (the case: k = 0)"),
    (["--disturbance-basis", "0", "--rel-degree", "1"],
     "--rel-degree 1 (the case: rho = 2)"),
    (["--zero", "kappa"], "--zero 'kappa' (the case: zero = [g, kappa])"),
    (["--zero", ""], "--zero '' (the case: zero = [g, kappa])"),
])  # fmt: skip
def test_flags_that_contradict_the_case_are_one_error(tmp_path: Path, capsys, flags: list[str],
                                                      named: str) -> None:  # fmt: skip
    line = _error(capsys, ["show", _case(tmp_path, FIXED), *flags])
    assert "t.toml: the shape flags contradict the case's design: " in line and named in line


def test_bad_case_file_is_one_error(tmp_path: Path, capsys) -> None:
    bad = case_text({"r = [10.0, 10.0]": "r = [10.0, 10.0, 10.0]"})
    line = _error(capsys, ["show", _case(tmp_path, bad)])
    assert line == "error: t.toml: [gains].r: must have N = 2 entries, got 3"
    assert "cannot read" in _error(capsys, ["show", str(tmp_path / "missing.toml")])
    unknown = case_text({"k = 0\n": 'k = 0\nzero = ["gamma"]\n'})
    assert "[design].zero" in _error(capsys, ["show", _case(tmp_path, unknown, "u.toml")])


def test_case_step_out_of_range_and_no_design(tmp_path: Path, capsys) -> None:
    line = _error(capsys, ["show", _case(tmp_path, FIXED), "--step", "3"])
    assert "--step must be in 1..N = 2, got 3" in line
    assert "give a case file or --order and --rel-degree" in _error(capsys, ["show"])
    assert "give a case file or --order and --rel-degree" in _error(capsys, ["show", "--order",
                                                                             "2"])  # fmt: skip


def test_tune_case_without_gains_shows_its_design(capsys) -> None:
    """show needs the shape, not the gains: a [tune] case without [gains] (what darcgen tune
    starts from) was refused as '[gains]: table is required'."""
    case = str(Path(__file__).parents[1] / "examples" / "cases" / "tune_third_order.toml")
    text = _printed(capsys, ["show", case, "--step", "1"])
    assert text == _printed(capsys, ["show", "--order", "3", "--rel-degree", "3",
                                     "--dynamic-order", "0", "--step", "1"])  # fmt: skip

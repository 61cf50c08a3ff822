"""The command line: every flag, every error path (one `error:` line, exit 2, nothing written),
atomic output, determinism across processes."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import types
from pathlib import Path

import pytest

from darcgen import __version__, cli
from darcgen.design import derive
from darcgen.emit import FUNCTIONS, output
from darcgen.exceptions import ShapeError
from darcgen.shape import Shape

SMALL = ["--order", "2", "--rel-degree", "1"]
EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "cases"


def _files(path: Path) -> list[str]:
    return sorted(p.name for p in path.iterdir())


def _error(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


# -- generate -------------------------------------------------------------------------------------


def test_generate_writes_every_language_and_a_summary(tmp_path, capsys):
    out = tmp_path / "o"
    assert cli.main([*SMALL, "--out", str(out)]) == 0
    assert _files(out) == ["darc_n2r1k1.c", "darc_n2r1k1.h", "darc_n2r1k1.py", "equations.md"]
    summary = capsys.readouterr().out
    design = derive(Shape(2, 1, 1))
    counts = ", ".join(f"{fn} {design.op_count(fn)}" for fn in FUNCTIONS)
    for part in ("darc_n2r1k1: shape (n, rho, k, p, l) = (2, 1, 1, 0, 0)", "states NX = 9",
                 "parameters NP = 29", f"operations: {counts}", "wrote",
                 " s (derivation"):  # fmt: skip
        assert part in summary
    assert _files(tmp_path) == ["o"]  # no staging directories left behind


def test_defaults_dynamic_order_name_and_out(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["--order", "3", "--rel-degree", "1"]) == 0  # k = n - rho = 2
    out = tmp_path / "generated" / "darc_n3r1k2"
    assert _files(out) == ["darc_n3r1k2.c", "darc_n3r1k2.h", "darc_n3r1k2.py", "equations.md"]
    header = (out / "darc_n3r1k2.h").read_text()
    assert "(n, rho, k, p, l) = (3, 1, 2, 0, 0)" in header
    assert ("darcgen --order 3 --rel-degree 1 --dynamic-order 2 --lang numpy,c,md "
            "--name darc_n3r1k2\n") in header  # fmt: skip


@pytest.mark.parametrize(("args", "message"), [
    (["--name", ""], "error: name '' must be a C identifier"),
    (["--out", ""], "error: argument --out: must not be empty"),
    (["design", "CASE", "--out", ""], "error: argument --out: must not be empty"),
    (["tune", "CASE", "--out", ""], "error: argument --out: must not be empty"),
])  # fmt: skip
def test_an_empty_name_or_out_is_refused_not_the_default(tmp_path, monkeypatch, capsys, args,
                                                        message):  # fmt: skip
    """An empty --name or --out (an unset shell variable) was read as absent: the files went
    to ./generated/ under the default name."""
    monkeypatch.chdir(tmp_path)
    argv = [a.replace("CASE", str(EXAMPLES / "third_order.toml")) for a in args]
    assert cli.main(argv if argv[0] in ("design", "tune") else [*SMALL, *argv]) == 2
    assert _error(capsys).startswith(message)
    assert not (tmp_path / "generated").exists()


def test_float_lang_and_name(tmp_path):
    out = tmp_path / "fw"
    argv = [*SMALL, "--float", "--lang", "c", "--name", "ctl", "--out", str(out)]
    assert cli.main(argv) == 0
    assert _files(out) == ["ctl.c", "ctl.h"]
    header = (out / "ctl.h").read_text()
    assert "typedef float ctl_real;" in header and "double" not in header
    assert f"--float --lang c --name ctl --out {out}" in header
    assert cli.main([*SMALL, "--float", "--lang", "c", "--out", str(tmp_path / "d")]) == 0
    assert _files(tmp_path / "d") == ["darc_n2r1k1_float.c", "darc_n2r1k1_float.h"]


@pytest.mark.parametrize(("langs", "files"), [
    ("md", ["equations.md"]), ("numpy,md", ["darc_n2r1k1.py", "equations.md"]),
    ("c", ["darc_n2r1k1.c", "darc_n2r1k1.h"]),
])  # fmt: skip
def test_lang_subsets(tmp_path, langs, files):
    assert cli.main([*SMALL, "--lang", langs, "--out", str(tmp_path / "o")]) == 0
    assert _files(tmp_path / "o") == files


def test_disturbance_flags(tmp_path):
    argv = ["--order", "3", "--rel-degree", "1", "--dynamic-order", "1", "--disturbance-basis",
            "1", "--disturbance-degree", "1", "--lang", "c", "--out", str(tmp_path / "o")]
    assert cli.main(argv) == 0
    header = (tmp_path / "o" / "darc_n3r1k1p1l1.h").read_text()
    assert "#define DARC_N3R1K1P1L1_NQ 1" in header and "d_lambda[2];" in header


def test_rerun_replaces_the_directory_as_a_whole(tmp_path):
    out = tmp_path / "o"
    assert cli.main([*SMALL, "--out", str(out)]) == 0
    (out / "__pycache__").mkdir()  # left by importing the module: disposable
    assert cli.main([*SMALL, "--lang", "md", "--out", str(out)]) == 0
    assert _files(out) == ["equations.md"]
    assert _files(tmp_path) == ["o"]


def test_a_failed_swap_keeps_the_old_output(tmp_path, monkeypatch, capsys):
    out = tmp_path / "o"
    assert cli.main([*SMALL, "--lang", "md", "--out", str(out)]) == 0
    before = (out / "equations.md").read_bytes()
    real_rename, calls = os.rename, []

    def rename(src, dst):
        calls.append(dst)
        if len(calls) == 2:  # the staging directory onto the target
            raise OSError(28, "No space left on device")
        real_rename(src, dst)

    monkeypatch.setattr(output, "_exchange", lambda a, b: False)  # the two-rename fallback
    monkeypatch.setattr(output.os, "rename", rename)
    assert cli.main([*SMALL, "--out", str(out)]) == 2
    assert "cannot write to" in _error(capsys)
    assert _files(out) == ["equations.md"] and (out / "equations.md").read_bytes() == before
    assert _files(tmp_path) == ["o"]


def test_check_flag(tmp_path, capsys):
    out = tmp_path / "o"
    assert cli.main([*SMALL, "--check", "--out", str(out)]) == 1
    assert "missing" in capsys.readouterr().err and not out.exists()
    assert cli.main([*SMALL, "--out", str(out)]) == 0
    capsys.readouterr()
    assert cli.main([*SMALL, "--check", "--out", str(out)]) == 0
    assert "up to date" in capsys.readouterr().out
    (out / "darc_n2r1k1.h").write_text("/* hand edit */\n")
    assert cli.main([*SMALL, "--check", "--out", str(out)]) == 1
    assert f"stale: {out / 'darc_n2r1k1.h'}: stale" in capsys.readouterr().err


# -- errors ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("argv", "message"), [
    (["--order", "4", "--rel-degree", "2", "--dynamic-order", "3"],
     "error: dynamic order k must be in 0..n - rho = 2, got k = 3"),
    (["--order", "2", "--rel-degree", "3"], "relative degree rho must be in 1..n = 2"),
    (["--order", "11", "--rel-degree", "1"], "order n must be in 1..10"),
    ([*SMALL, "--disturbance-degree", "1"], "only used with p > 0"),
    ([*SMALL, "--disturbance-basis", "1", "--disturbance-degree", "1"], "l must be in 0..n - 2"),
    ([*SMALL, "--lang", "numpy,fortran"], "unknown language 'fortran'; choose from numpy, c, md"),
    ([*SMALL, "--name", "9lives"], "name '9lives' must be a C identifier"),
    ([*SMALL, "--name", "vcm-k1"], "must be a C identifier"),
    (["--rel-degree", "1"], "the following arguments are required: --order"),
    ([], "the following arguments are required: --order, --rel-degree"),
    (["--order", "four", "--rel-degree", "1"], "argument --order: invalid int value: 'four'"),
    ([*SMALL, "--frobnicate"], "unrecognized arguments: --frobnicate"),
    (["show", *SMALL, "--step", "3"], "--step must be in 1..N = 2, got 3"),
    # a first word that is no subcommand said "required: --order, --rel-degree"
    (["simulat", "case.toml"], "'simulat' is not a subcommand (did you mean 'simulate'?); the "
                               "subcommands are show, vcm, design, simulate,"),
    (["case.toml"], "'case.toml' is not a subcommand; a case file goes after a subcommand, e.g. "
                    "darcgen simulate case.toml"),
])  # fmt: skip
def test_errors_are_one_line_exit_2_and_write_nothing(argv, message, tmp_path, capsys):
    out = tmp_path / "o"
    assert cli.main([*argv, "--out", str(out)] if argv[:1] != ["show"] else argv) == 2
    assert message in _error(capsys)
    assert _files(tmp_path) == []


def test_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert cli.main([*SMALL, "--out", str(blocker)]) == 2
    assert "exists and is not a directory" in _error(capsys)
    assert cli.main([*SMALL, "--out", str(blocker / "sub")]) == 2
    assert f"cannot write to {blocker / 'sub'}" in _error(capsys)
    assert _files(tmp_path) == ["file"] and blocker.read_text() == "x"


def test_out_with_foreign_files_is_refused_untouched(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert cli.main([*SMALL, "--out", str(tmp_path)]) == 2
    assert "holds files this write does not replace (notes.txt;" in _error(capsys)
    assert _files(tmp_path) == ["notes.txt"]


def test_debug_shows_the_traceback():
    with pytest.raises(ShapeError, match="dynamic order"):
        cli.main(["--order", "2", "--rel-degree", "1", "--dynamic-order", "5", "--debug"])


def test_help_documents_every_flag(capsys):
    assert cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    for flag in ("--order", "--rel-degree", "--dynamic-order", "--disturbance-basis",
                 "--disturbance-degree", "--float", "--lang", "--name", "--out", "--check",
                 "--debug", "--version", "show"):  # fmt: skip
        assert flag in text, flag
    assert cli.main(["show", "--help"]) == 0
    text = capsys.readouterr().out
    for flag in ("--order", "--step", "--latex", "--debug"):
        assert flag in text
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"darcgen {__version__}"


# -- show and subcommands -------------------------------------------------------------------------


def test_show_prints_the_equations(capsys, tmp_path):
    assert cli.main(["show", *SMALL]) == 0
    text = capsys.readouterr().out
    design = derive(Shape(2, 1, 1))
    assert "operations " + ", ".join(f"{fn} {design.op_count(fn)}" for fn in FUNCTIONS) in text
    assert "# Step 1" in text and "# Step 2" in text and "z_1 = y - yr_0" in text
    assert "D_2 = d alpha_1 / d y" in text and "u_k = alpha_2" in text
    assert cli.main(["show", *SMALL, "--step", "1"]) == 0
    text = capsys.readouterr().out
    assert "# Step 1" in text and "# Step 2" not in text and "alpha_1 = " in text
    assert cli.main(["show", *SMALL, "--latex"]) == 0
    blocks = re.findall(r"^\$\$ (.*) \$\$$", capsys.readouterr().out, flags=re.M)
    assert cli.main([*SMALL, "--lang", "md", "--out", str(tmp_path / "o")]) == 0
    md = (tmp_path / "o" / "equations.md").read_text()
    assert blocks and all(f"$$\n{b}\n$$" in md for b in blocks)  # the same formulas
    capsys.readouterr()
    assert cli.main(["show", *SMALL, "--zero", "kappa"]) == 0
    text = capsys.readouterr().out
    fixed = derive(Shape(2, 1, 1), zero=["kappa"])
    assert (", ".join(f"{fn} {fixed.op_count(fn)}" for fn in FUNCTIONS)
            + "; gains fixed at 0: kappa") in text and "kappa" not in text.split("\n", 1)[1]


def test_registered_subcommands_dispatch(monkeypatch, capsys):
    seen = {}
    ping = types.ModuleType("darcgen_test_ping")
    ping.configure = lambda parser: parser.add_argument("--count", type=int, default=1)
    ping.run = lambda options: seen.update(count=options.count) or 0
    monkeypatch.setitem(sys.modules, ping.__name__, ping)
    monkeypatch.setitem(cli.COMMANDS, "ping", cli.Command("Answer.", ping.__name__))
    assert cli.main(["ping", "--count", "3"]) == 0 and seen == {"count": 3}
    assert cli.main(["--help"]) == 0
    assert "ping       Answer." in capsys.readouterr().out


# -- determinism ----------------------------------------------------------------------------------


def test_output_is_byte_identical_across_processes_and_hash_seeds(tmp_path):
    outputs = []
    for seed in ("0", "1", "4242"):
        cwd = tmp_path / seed
        cwd.mkdir()
        env = {**os.environ, "PYTHONHASHSEED": seed}
        argv = [sys.executable, "-m", "darcgen", "--order", "4", "--rel-degree", "1",
                "--dynamic-order", "2", "--out", "gen"]  # fmt: skip
        subprocess.run(argv, cwd=cwd, env=env, check=True, capture_output=True)
        outputs.append({p.name: p.read_bytes() for p in sorted((cwd / "gen").iterdir())})
    assert len(outputs[0]) == 4
    assert outputs[0] == outputs[1] == outputs[2]


def test_vcm_unwritable_output_is_one_line(tmp_path, capsys):
    """`darcgen vcm` refuses an unwritable --out before any of the expensive work."""
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert cli.main(["vcm", "--out", str(blocker / "out"), "--samples", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: cannot write to")
    assert not (blocker / "out").exists()


def test_generate_never_loads_the_simulation_stack(tmp_path):
    """Subcommand modules load on use: generating needs SymPy and Jinja2, not python-control,
    SciPy's integrators or matplotlib (which would cost seconds of every `darcgen` call)."""
    code = ("import json, sys\nfrom darcgen.cli import main\n"
            f"status = main(['--order', '2', '--rel-degree', '1', '--out', {str(tmp_path)!r}])\n"
            "print(json.dumps([status, sorted(sys.modules)]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300).stdout.splitlines()[-1]  # fmt: skip
    status, loaded = json.loads(out)
    assert status == 0
    tops = {m.split(".")[0] for m in loaded}
    assert not {"control", "matplotlib"} & tops
    assert "darcgen.cases" not in loaded and "darcgen.simulation" not in loaded
    assert "sympy" in tops

"""No code injection through user strings: hostile ``--out`` text, commands and case file
paths reach the generated files only as comment or docstring text, and bad names are refused.

The rendered files of a hostile command are compared with those of a benign one: everything
after the preamble's comment (or docstring) must be the same, so the hostile text is nowhere
else; the C also compiles with the strict flags and the NumPy module is executed.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import importlib.util
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from emit_support import design
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_case import BASE

import darcgen.emit as emit
from darcgen import cli
from darcgen.build.compiler import STRICT_FLAGS
from darcgen.cases import parse
from darcgen.cases.design import design_files, params_header
from darcgen.emit import c99_backend, markdown_backend, numpy_backend, printing, step
from darcgen.emit.core import build_programs, check_name, cli_command, escape, preamble
from darcgen.emit.equations import equations
from darcgen.exceptions import CaseError, EmitError
from darcgen.shape import Shape

SHAPE = Shape(2, 1, 1)
NAME = "h"
LANGS = ["numpy", "c", "md"]
#: A file the hostile payloads try to create: it must never exist.
MARKER = Path(tempfile.gettempdir()) / f"darcgen-pwned-{os.getpid()}"
PAYLOADS = [
    'x"""; import os; os.system("touch PWNED"); """y',
    f'"""; import pathlib; pathlib.Path("{MARKER}").touch(); """',
    f"'''\n__import__('pathlib').Path('{MARKER}').touch()\n'''",
    "a*/ int injected; /*",
    "*/\nint injected;\n/*",
    "bsl\\N",
    "trailing\\",
    "??/",
    "-->\n<script>alert(1)</script>\n<!--",
    "```\n# heading\n```",
    "$(touch PWNED); `touch PWNED`",
]
PIECES = ['"""', "'''", '"', "'", "*/", "/*", "/", "*", "\\", "\\N", "\\x", "\\u", "??", "?",
          "-->", "<!--", "--!>", "<", ">", "&", "`", "```", "\n", "\r", "\0", "\t", "\x0b",
          "\x7f", "\x85", "é", "\u2028", "\ufeff", "\U0001f600", "\ud800", *PAYLOADS]  # fmt: skip
HOSTILE = st.lists(st.one_of(st.sampled_from(PIECES), st.text(max_size=6)), max_size=8).map("".join)
SLOW = settings(max_examples=300, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])  # fmt: skip


@pytest.fixture(autouse=True)
def _no_marker():
    """Every test here ends with the payloads' marker file absent."""
    MARKER.unlink(missing_ok=True)
    yield
    assert not MARKER.exists(), "a hostile string ran code"


# -- escape -----------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(text=HOSTILE, lang=st.sampled_from(["c", "python", "markdown"]))
def test_escape_is_printable_ascii_and_round_trips(text, lang):
    """The escapes are Python's and C's own: decoding them gives the text back (in Python a
    lone surrogate's or a tab's escape text, which a docstring keeps on every Python)."""
    safe = escape(text, lang)
    assert all(" " <= c <= "~" for c in safe), safe
    assert safe.encode("ascii").decode("unicode_escape") == (
        _spelled_for_python(text) if lang == "python" else text)
    assert not safe.endswith("\\")
    forbidden = {"c": ["/*", "*/", "??"], "python": ['"'], "markdown": ["<", ">", "`", "&"]}
    assert not [s for s in forbidden[lang] if s in safe], safe


def _spelled_for_python(text: str) -> str:
    """``text`` with each lone surrogate and tab as the characters of its escape."""
    return "".join("\\x09" if c == "\t" else f"\\u{ord(c):04x}" if 0xD800 <= ord(c) <= 0xDFFF
                   else c for c in text)  # fmt: skip


def test_a_numpy_module_of_an_undecodable_out_path_imports(tmp_path: Path) -> None:
    """An --out with a byte that is not UTF-8 (a surrogate once decoded, as os.fsdecode does):
    the module's docstring spells it, and the file imports from disk (Python 3.13 refuses to
    compile a docstring holding the surrogate)."""
    out = os.fsdecode(b"gen/\xff-x")
    assert "\udcff" in out
    source = _render(cli_command(SHAPE, NAME, LANGS, out=out))[f"{NAME}.py"]
    assert "\\x5cudcff-x" in source
    path = tmp_path / f"{NAME}.py"
    path.write_text(source, encoding="ascii")
    spec = importlib.util.spec_from_file_location("hostile_out", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert "--out 'gen/\\udcff-x'" in module.__doc__


def test_escape_leaves_ordinary_commands_alone():
    command = cli_command(SHAPE, NAME, LANGS, float_build=True, out="gen/x-1,2.d")
    assert command.endswith("--out gen/x-1,2.d")
    for lang in ("c", "python", "markdown"):
        assert escape(command, lang) == command


def test_command_is_shell_quoted():
    command = cli_command(SHAPE, NAME, ["c"], out="a b'; rm -rf ~")
    assert command.endswith("""--out 'a b'"'"'; rm -rf ~'""")


# -- the rendered files -----------------------------------------------------------------------


@functools.cache
def _programs() -> dict:
    return build_programs(design(SHAPE))


#: Printed programs by (function, printer class, float build), see :func:`_render`.
_PRINTED: dict = {}


def _cached_print(program, printer):
    key = (program.function, type(printer), getattr(printer, "float_build", False))
    if key not in _PRINTED:
        _PRINTED[key] = printing.print_program(program, printer)
    return _PRINTED[key]


def _render(command: str) -> dict[str, str]:
    """``render`` of the real templates, with the programs built and printed and the equations
    written once (the user text never reaches them), so that hundreds of commands take
    seconds."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(emit, "build_programs", lambda _design: _programs())
        mp.setattr(c99_backend, "print_program", _cached_print)
        mp.setattr(c99_backend, "fused", _cached_fused)
        mp.setattr(numpy_backend, "print_program", _cached_print)
        mp.setattr(markdown_backend, "equations", _equations)
        return emit.render(design(SHAPE), NAME, LANGS, command=command)


def _cached_fused(rhs, shape: Shape):
    return _fused(shape)


@functools.cache
def _fused(shape: Shape):
    return step.fused(_programs()["rhs"], shape)  # the real one, not the patched name


@functools.cache
def _shape_equations(shape: Shape):
    return equations(design(shape))


def _equations(design_):
    return _shape_equations(design_.shape)


@functools.cache
def _benign() -> dict[str, str]:
    return _render(cli_command(SHAPE, NAME, LANGS, out="benign"))


@functools.cache
def _benign_code() -> str:
    """The NumPy module of a benign command without its docstring, as an AST dump."""
    return ast.dump(ast.Module(ast.parse(_benign()[f"{NAME}.py"]).body[1:], []))


def _split(text: str, end: str) -> tuple[str, str]:
    head, sep, rest = text.partition(end)
    assert sep, f"no {end!r} in the file"
    return head, rest


def test_cached_render_is_the_real_render():
    command = cli_command(SHAPE, NAME, LANGS, out="benign")
    assert _render(command) == emit.render(design(SHAPE), NAME, LANGS, command=command)


@SLOW
@given(out=HOSTILE)
def test_hostile_out_stays_in_the_numpy_docstring(out):
    command = cli_command(SHAPE, NAME, LANGS, out=out)
    source = _render(command)[f"{NAME}.py"]
    assert source.isascii()
    tree = ast.parse(source)
    docstring = ast.get_docstring(tree, clean=False)
    assert docstring is not None
    head = "\n".join(preamble(design(SHAPE), NAME, _spelled_for_python(command)))
    assert docstring.startswith(head + "\n\n")
    assert ast.dump(ast.Module(tree.body[1:], [])) == _benign_code()
    namespace: dict = {"__name__": "hostile"}
    exec(compile(tree, f"{NAME}.py", "exec"), namespace)  # importing it runs nothing else
    assert namespace["__doc__"] == docstring


@SLOW
@given(out=HOSTILE)
def test_hostile_out_stays_in_the_c_comment(requires_cc, out):
    files = _render(cli_command(SHAPE, NAME, LANGS, out=out))
    with tempfile.TemporaryDirectory() as tmp:
        for fname in (f"{NAME}.h", f"{NAME}.c"):
            text = files[fname]
            assert text.isascii()
            head, rest = _split(text, "*/")
            assert head.startswith("/*\n") and head.count("/*") == 1
            assert rest == _split(_benign()[fname], "*/")[1]
            (Path(tmp) / fname).write_text(text)
        subprocess.run([requires_cc, *STRICT_FLAGS, "-fsyntax-only", f"{NAME}.c"], cwd=tmp,
                       check=True, capture_output=True)  # fmt: skip


@SLOW
@given(out=HOSTILE)
def test_hostile_out_stays_in_the_markdown_comment(out):
    text = _render(cli_command(SHAPE, NAME, LANGS, out=out))[markdown_backend.FILENAME]
    assert text.isascii()
    head, rest = _split(text, "-->")
    assert head.startswith("<!--\n") and head.count("<") == 1 and "`" not in head
    assert rest == _split(_benign()[markdown_backend.FILENAME], "-->")[1]


@pytest.mark.parametrize("out", PAYLOADS[:1] + PAYLOADS[3:6])
def test_cli_records_hostile_out_harmlessly(tmp_path, monkeypatch, out):
    """The defects of issue 10 through the real command line: the module imports and runs
    nothing, the C holds the text only in its comment."""
    monkeypatch.chdir(tmp_path)
    assert cli.main(["--order", "2", "--rel-degree", "1", "--name", NAME, "--out", out]) == 0
    written = {p.name: p.read_text() for p in (tmp_path / out).iterdir()}
    subprocess.run([sys.executable, "-c", f"import {NAME}"], cwd=tmp_path / out, check=True)
    assert not (tmp_path / out / "PWNED").exists() and not (tmp_path / "PWNED").exists()
    assert "int injected" not in _split(written[f"{NAME}.c"], "*/")[1]
    assert written[f"{NAME}.py"].splitlines()[3] == "    " + escape(
        cli_command(SHAPE, NAME, LANGS, out=out), "python")


# -- the case workflow ------------------------------------------------------------------------


@functools.cache
def _model():
    return parse(BASE, "t.toml").build()


@SLOW
@given(case_file=HOSTILE)
def test_hostile_case_path_stays_in_the_params_header_comment(requires_cc, case_file):
    model = _model()
    model = dataclasses.replace(model, case=dataclasses.replace(model.case, file=case_file))
    name = model.case.name
    text = params_header(model, design(model.shape), name, False)
    assert text.isascii()
    first, sep, rest = text.partition("\n")
    assert first.startswith("/* ") and first.endswith(" */") and first.count("*/") == 1
    assert rest == params_header(_model(), design(model.shape), name, False).partition("\n")[2]
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / f"{name}.h").write_text(_header(name))
        main = f"int main(void) {{ return (int){name.upper()}_PARAMS.delta; }}\n"
        (Path(tmp) / "main.c").write_text(f'#include "{name}_params.h"\n{main}')
        (Path(tmp) / f"{name}_params.h").write_text(text)
        subprocess.run([requires_cc, *STRICT_FLAGS, "-fsyntax-only", "main.c"], cwd=tmp,
                       check=True, capture_output=True)  # fmt: skip


@functools.cache
def _header(name: str) -> str:
    return emit.render(design(_model().shape), name, ["c"])[f"{name}.h"]


def test_case_description_reaches_no_generated_file():
    marker = 'd*/ """ --> `x` \\N'
    model = parse(f"[case]\ndescription = '{marker}'\n{BASE}", "t.toml").build()
    assert model.case.description == marker
    files = design_files(model, model.report())
    assert not [f for f, text in files.items() if marker in text]


# -- names ------------------------------------------------------------------------------------

BAD_NAMES = ["_", "_x", "__x", "x_", "a__b", "int", "double", "float", "while", "_Bool", "bool",
             "restrict", "class", "def", "lambda", "None", "math", "stdio",
             "numpy", "dg", "DG"]  # fmt: skip


@pytest.mark.parametrize("bad", BAD_NAMES)
def test_reserved_keyword_and_taken_names_are_refused(bad):
    with pytest.raises(EmitError, match="name") as info:
        check_name(bad)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("bad", ["int", "_", "class", "x_"])
def test_cli_refuses_bad_names_with_one_error_line(tmp_path, capsys, bad):
    out = tmp_path / "o"
    assert cli.main(["--order", "2", "--rel-degree", "1", "--name", bad, "--out", str(out)]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and repr(bad) in lines[0], lines
    assert not out.exists()


def test_case_file_refuses_a_keyword_name():
    with pytest.raises(CaseError, match=r"\[case\].*'int'"):
        parse(f'[case]\nname = "int"\n{BASE}', "t.toml")


def test_ordinary_names_pass():
    for good in ("vcm_k1", "x", "darc_n4r1k3_float", "h2", "Ctl"):
        assert check_name(good) == good

"""darcgen.build: compiler discovery, cache and errors (compiler.py), and the ctypes wrapper of
the compiled contract API (ctypes_controller.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from darcgen.build import compiler
from darcgen.build.compiler import DEFAULT_FLAGS, compile_shared, find_compiler
from darcgen.build.ctypes_controller import CController, harness_source
from darcgen.build.numpy_controller import NumpyController, load_module
from darcgen.exceptions import CompilerError, ParameterError, ShapeError
from darcgen.shape import Shape

fake = load_module(Path(__file__).parent / "fixtures" / "fake_controller.py")

S1 = Shape(2, 1, 1)
SP = Shape(2, 1, 1, p=1, l=0)
HELLO = {"hello.c": "int hello_answer(void) { return 42; }\n"}


# -- compiler discovery -------------------------------------------------------------------------


def test_find_compiler_honours_cc_and_falls_back(monkeypatch, requires_cc):
    monkeypatch.setenv("CC", requires_cc)
    assert find_compiler() == requires_cc
    monkeypatch.setenv("CC", "/nonexistent/bin/cc-nope")
    assert find_compiler() not in (None, "/nonexistent/bin/cc-nope")


def test_find_compiler_returns_none_without_any(monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(compiler.shutil, "which", lambda name: None)
    assert find_compiler() is None
    with pytest.raises(CompilerError, match="no C compiler"):
        compile_shared(HELLO, "hello")


# -- compile, cache, errors ---------------------------------------------------------------------


def test_compile_and_cache_reuse(tmp_path, monkeypatch, requires_cc):
    lib = compile_shared(HELLO, "hello", cache=tmp_path)
    assert lib.parent.parent == tmp_path and lib.exists()
    assert [p.name for p in tmp_path.iterdir()] == [lib.parent.name]  # no temporary build left
    assert sorted(p.name for p in lib.parent.iterdir()) == [lib.name, "sha256"]
    import ctypes

    assert ctypes.CDLL(str(lib)).hello_answer() == 42

    def no_compiler(cmd, cwd):
        raise AssertionError("the compiler must not run on a cache hit")

    monkeypatch.setattr(compiler, "_run_compiler", no_compiler)
    assert compile_shared(HELLO, "hello", cache=tmp_path) == lib
    monkeypatch.setenv("DARCGEN_CACHE", str(tmp_path))
    assert compile_shared(HELLO, "hello") == lib  # the default cache is $DARCGEN_CACHE


def test_cache_key_covers_sources_flags_and_float_build(tmp_path, monkeypatch, requires_cc):
    calls = []

    def fake_compiler(cmd, cwd):  # records the call and "builds" the library
        calls.append(cmd)
        (Path(cwd) / cmd[cmd.index("-o") + 1]).write_bytes(b"lib")
        return compiler.subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(compiler, "_run_compiler", fake_compiler)
    base = compile_shared(HELLO, "hello", cache=tmp_path)
    variants = {
        compile_shared({"hello.c": HELLO["hello.c"] + "\n"}, "hello", cache=tmp_path),
        compile_shared(HELLO, "hello", flags=("-O0",), cache=tmp_path),
        compile_shared(HELLO, "hello", float_build=True, cache=tmp_path),
    }
    assert len(calls) == 4 and base not in variants and len(variants) == 3
    assert "-DDARCGEN_FLOAT=1" in calls[-1] and "-lm" in calls[-1]
    compile_shared(HELLO, "hello", cache=tmp_path)
    assert len(calls) == 4


def test_compile_error_raises_with_the_first_error_line(tmp_path, requires_cc):
    bad = {"bad.c": "int f(void)\n{\n    return undeclared_thing;\n}\n"}
    with pytest.raises(CompilerError, match=r"error.*undeclared_thing") as info:
        compile_shared(bad, "bad", cache=tmp_path)
    assert "bad.c" in str(info.value) and "undeclared_thing" in info.value.stderr
    assert list(tmp_path.iterdir()) == []  # the failed build left nothing behind


def test_bad_source_arguments(tmp_path):
    with pytest.raises(CompilerError, match="no .c file"):
        compile_shared({"x.h": "int x;\n"}, "x", cc="cc", cache=tmp_path)
    with pytest.raises(CompilerError, match="plain file name"):
        compile_shared({"sub/x.c": "int x;\n"}, "x", cc="cc", cache=tmp_path)
    with pytest.raises(CompilerError, match="C identifier"):
        compile_shared(HELLO, "not-an-identifier", cc="cc", cache=tmp_path)
    with pytest.raises(CompilerError, match="cannot read"):
        compile_shared([tmp_path / "missing.c"], "x", cc="cc", cache=tmp_path)


def test_sources_as_paths(tmp_path, requires_cc):
    src = tmp_path / "src"
    src.mkdir()
    for fname, text in fake.c_sources(S1, "fk_paths").items():
        (src / fname).write_text(text)
    ctl = CController.from_sources(sorted(src.iterdir()), S1, cache=tmp_path / "cache")
    assert ctl.name == "fk_paths" and ctl.has_harness


# -- the compiled contract API ------------------------------------------------------------------


@pytest.mark.parametrize("shape", [S1, SP], ids=lambda s: s.tag)
def test_c_functions_match_the_numpy_form(shape, requires_cc):
    ctl = CController.from_sources(fake.c_sources(shape, f"fk_api_{shape.tag}"), shape)
    ref = NumpyController(fake.numpy_module(shape))
    P = fake.params(shape, gamma=2.0, r=0.3, w=0.4, kappa=0.2, delta=0.1, d_lambda=0.5)
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, y = rng.normal(size=shape.nx), float(rng.normal())
        yr, q = rng.normal(size=shape.nyr), rng.normal(size=shape.nq)
        xd, u, z = ctl.rhs(x, y, yr, q, P)
        xd0, u0, z0 = ref.rhs(x, y, yr, q, P)
        np.testing.assert_allclose(xd, xd0, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose([u, *z], [u0, *z0], rtol=1e-13, atol=1e-14)
        assert ctl.law(x, y, yr, q, P) == pytest.approx(float(ref.law(x, y, yr, q, P)), rel=1e-13)
        np.testing.assert_allclose(ctl.init_chain(x, y, yr, q, P), ref.init_chain(x, y, yr, q, P))
        x1, u1 = ctl.step(x, y, yr, q, P, 0.01)
        x2, u2 = ref.step(x, y, yr, q, P, 0.01)
        np.testing.assert_allclose(x1, x2, rtol=1e-13, atol=1e-14)
        assert u1 == pytest.approx(float(u2), rel=1e-13)
    x_in = np.ascontiguousarray(x)
    x_keep = x_in.copy()
    ctl.step(x_in, y, yr, q, P, 0.01)
    np.testing.assert_array_equal(x_in, x_keep)  # step does not modify its input ...
    out, _ = ctl.step(x_in, y, yr, q, P, 0.01, out=x_in)  # ... unless asked to
    assert out is x_in and not np.array_equal(x_in, x_keep)
    with pytest.raises(ParameterError, match="x has shape"):
        ctl.rhs(x[:-1], y, yr, q, P)


def test_float_build_uses_float32(requires_cc):
    ctl = CController.from_sources(fake.c_sources(S1, "fk_f32"), S1, float_build=True)
    assert ctl.dtype == np.float32
    ref = NumpyController(fake.numpy_module(S1))
    P, x = fake.params(S1, gamma=1.0), np.linspace(-1, 1, S1.nx)
    xd, u, z = ctl.rhs(x, 0.3, [1.0, 0.5, 0.0], None, P)
    assert xd.dtype == np.float32
    np.testing.assert_allclose(xd, ref.rhs(x, 0.3, np.array([1.0, 0.5, 0.0]), None, P)[0],
                               rtol=1e-6, atol=1e-6)  # fmt: skip


def test_library_checks(tmp_path, requires_cc):
    lib = compile_shared(HELLO, "hello", cache=tmp_path)
    with pytest.raises(CompilerError, match="lacks the fk_"):
        CController(lib, S1, "fk")
    ctl = CController.from_sources(fake.c_sources(S1, "fk_check"), S1)
    with pytest.raises(ShapeError, match="NX"):
        CController(ctl.lib, Shape(3, 1, 1), "fk_check")
    with pytest.raises(CompilerError, match="float_build"):
        CController(ctl.lib, S1, "fk_check", float_build=True)
    bare = CController.from_sources(fake.c_sources(S1, "fk_bare"), S1, harness=False)
    assert not bare.has_harness and bare.dtype == np.float64


@pytest.mark.parametrize("compiler", ["cc", "clang"])
def test_harness_and_fake_compile_warning_free(compiler, request, tmp_path):
    cc = request.getfixturevalue("requires_cc" if compiler == "cc" else "requires_clang")
    files = fake.c_sources(SP, "fk_werror")
    files["fk_werror_harness.c"] = harness_source("fk_werror")
    for float_build in (False, True):
        compile_shared(files, "fk_werror", cc=cc, flags=(*DEFAULT_FLAGS, "-Werror"),
                       float_build=float_build, cache=tmp_path)  # fmt: skip


def test_harness_text_names_the_design():
    text = harness_source("vcm_k1")
    assert '#include "vcm_k1.h"' in text and "VCM_K1_NX" in text and "@" not in text
    assert "vcm_k1_sim_sampled" in text and "vcm_k1_sim_continuous" in text


def test_the_compilers_own_temporaries_go_to_its_working_directory(tmp_path: Path) -> None:
    """A killed gcc cannot remove its cc*.s: they go where the caller removes them."""
    proc = compiler._run_compiler(["sh", "-c", 'printf "%s %s %s" "$TMPDIR" "$TMP" "$TEMP"'],
                                  tmp_path)  # fmt: skip
    assert proc.stdout.split() == [str(tmp_path)] * 3

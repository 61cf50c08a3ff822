"""The emitted C99 pair: its API and text, compiled with gcc and clang, against the NumPy module
(double to 1e-12, float to 1e-4), and run under AddressSanitizer/UBSan in a separate driver."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
from emit_support import (
    DISTURBED,
    IDS,
    SANITIZE_ENV,
    SHAPES,
    c_controller,
    c_files,
    compare_with_numpy,
    inputs,
    name_of,
    reference,
    relative_error,
    sanitized_driver,
)

from darcgen.build.compiler import STRICT_FLAGS
from darcgen.build.ctypes_controller import CController
from darcgen.build.driver import TIMED, run_cases, time_calls
from darcgen.discretization import discrete_slices, nd
from darcgen.exceptions import DriverError
from darcgen.shape import Shape

ALL = [*SHAPES, DISTURBED]
ALL_IDS = [*IDS, DISTURBED.tag]


@pytest.mark.parametrize("shape", ALL, ids=ALL_IDS)
def test_double_c_equals_numpy(shape, cc):
    compare_with_numpy(shape, c_controller(shape, cc), 1e-12)


@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_float_c_is_close_to_numpy(shape, cc):
    ctl = c_controller(shape, cc, float_build=True)
    assert ctl.dtype == np.float32
    compare_with_numpy(shape, ctl, 1e-4)


@pytest.mark.parametrize(
    ("shape", "float_build"),
    [*((s, False) for s in ALL), (Shape(4, 1, 1), True)],
    ids=[*ALL_IDS, "n4r1k1_float"],
)
def test_sanitized_driver_runs_clean(shape, float_build, requires_cc, tmp_path):
    """ASan + UBSan (any report aborts); the driver's outputs still match the NumPy module."""
    exe = sanitized_driver(c_files(shape, float_build), name_of(shape, float_build), tmp_path,
                           requires_cc, float_build)  # fmt: skip
    P, cases = inputs(shape)
    results = run_cases(exe, shape, P, cases, env=SANITIZE_ENV)
    assert len(results) == len(cases)
    tol = 1e-4 if float_build else 1e-12
    eps = float(np.finfo(np.float32 if float_build else np.float64).eps)
    th = shape.state_slices["theta_hat"]
    for c, got in zip(cases, results, strict=True):
        for key, want in reference(shape, c, P).items():
            assert relative_error(got[key], want) <= tol, key
        # one compensated step from xc = 0 and the plain _step: the same status, u and x up to
        # rounding; xc is what x's sum lost
        assert got["step_compensated_status"][0] == got["step_status"][0]
        assert relative_error(got["step_compensated_u"], got["step_u"]) <= tol
        x_c, xc = got["step_compensated_x"], got["step_compensated_xc"]
        assert relative_error(x_c, got["step_x"]) <= tol
        assert np.all(np.abs(xc) <= eps * np.abs(x_c))
        clamped = (x_c[th] == P[shape.param_slices["theta_min"]]) | (
            x_c[th] == P[shape.param_slices["theta_max"]])  # fmt: skip
        assert np.all(xc[th][clamped] == 0.0)


def test_harness_of_cbuild_links_against_the_emitted_pair(requires_cc):
    """cbuild's closed-loop harness (DEFAULT_FLAGS) uses only the contract's API and macros."""
    shape = Shape(4, 1, 1)
    ctl = CController.from_sources(c_files(shape), shape, name_of(shape), cc=requires_cc)
    assert ctl.has_harness  # the harness checked NX, NP, NYR, NQ, NSTEPS against the shape


# -- the text -------------------------------------------------------------------------------------


def _api(name: str, T: str) -> list[str]:
    common = f"const {name}_params *P, const {T} *x, {T} y, const {T} *yr, const {T} *q"
    return [
        f"void {name}_rhs({common}, {T} *xdot, {T} *u, {T} *z);",
        f"{T} {name}_law({common});",
        f"void {name}_init_chain({common}, {T} *x_out);",
        f"int {name}_check_params(const {name}_params *P);",
        f"void {name}_prepare(const {name}_params *P, {name}_discrete *D);",
        f"int {name}_discrete_size(void);",
        f"int {name}_step(const {name}_params *P, const {name}_discrete *D, {T} *x, {T} y, "
        f"const {T} *yr, const {T} *q, {T} *u);",
        f"int {name}_step_compensated(const {name}_params *P, const {name}_discrete *D, "
        f"{T} *x, {T} *xc, {T} y, const {T} *yr, const {T} *q, {T} *u);",
        f"int {name}_step_rk4(const {name}_params *P, {T} *x, {T} y, const {T} *yr, "
        f"const {T} *q, {T} dt, {T} *u);",
        f"int {name}_step_rk4_compensated(const {name}_params *P, {T} *x, {T} *xc, {T} y, "
        f"const {T} *yr, const {T} *q, {T} dt, {T} *u);",
    ]


@pytest.mark.parametrize(("shape", "float_build"),
                         [(Shape(2, 1, 1), False), (DISTURBED, True)], ids=["double", "float"])
def test_header_declares_exactly_the_contract_api(shape, float_build):
    name = name_of(shape, float_build)
    NAME, T = name.upper(), "float" if float_build else "double"
    header = c_files(shape, float_build)[f"{name}.h"]
    flat = " ".join(header.split())
    for prototype in _api(name, T):
        assert prototype in flat, prototype
    assert len(re.findall(rf"\b{name}_\w+\(", header)) == 10
    nc = int(re.search(rf"#define {NAME}_NC (\d+)\n", header).group(1))
    assert nc > 0  # every design has constants of P (b_low at least)
    sizes = {"NX": shape.nx, "NP": shape.np, "NYR": shape.nyr, "NQ": shape.nq,
             "NSTEPS": shape.nsteps, "NTHETA": shape.ntheta, "ND": nd(shape) + nc}  # fmt: skip
    for key, value in sizes.items():
        assert f"#define {NAME}_{key} {value}\n" in header
    discrete = {**discrete_slices(shape), "c": slice(nd(shape), nd(shape) + nc)}
    for struct, slices in (("params", shape.param_slices), ("discrete", discrete)):
        body = re.search(rf"typedef struct {name}_{struct} {{\n(.*?)\n}}", header, re.S)
        fields = re.findall(rf"^    {T} (\w+)(?:\[(\d+)\])?;", body.group(1), flags=re.M)
        layout = [(key, sl.stop - sl.start) for key, sl in slices.items()]
        assert [(f, int(n or 1)) for f, n in fields] == layout
    layout = [(key, sl.stop - sl.start) for key, sl in shape.param_slices.items()]
    assert ("d_lambda" in dict(layout)) == (shape.p > 0)
    assert f"#ifndef {NAME}_H\n#define {NAME}_H" in header
    assert 'extern "C" {' in header and "#include" not in header


@pytest.mark.parametrize("float_build", [False, True], ids=["double", "float"])
def test_source_has_no_heap_globals_recursion_or_library_calls(float_build):
    shape = Shape(4, 1, 3)
    name = name_of(shape, float_build)
    source = c_files(shape, float_build)[f"{name}.c"]
    assert re.findall(r"#include .*", source) == [f'#include "{name}.h"']
    assert not re.search(r"\b(malloc|calloc|realloc|free|extern)\b", source)
    # "static" only for the file-local helpers of the step functions (no static data)
    helpers = {"increment": "void", "finite": "int",
               "inputs_ok": "int", "hold": "double" if not float_build else "float",
               "clamp": "void", "accept": "int", "finish": "int"}  # fmt: skip
    statics = re.findall(r"\bstatic\b.*", source)
    assert len(statics) == len(helpers)
    found = {m.group(2): m.group(1) for line in statics
             if (m := re.match(rf"static (\w+) {name}_(\w+)\(", line))}  # fmt: skip
    assert found == helpers
    calls = re.findall(r"\b(\w+)\(", source)
    functions = ("rhs", "law", "init_chain", "check_params", "prepare", "discrete_size", "step",
                 "step_compensated", "step_rk4", "step_rk4_compensated", *helpers)
    allowed = {f"{name}_{fn}" for fn in functions} | {"sizeof", "defined"}  # (#if defined)
    assert set(calls) <= allowed  # pure arithmetic: no math library, no other functions
    body_of = dict(re.findall(r"\n\w[^\n]* (\w+)\([^{]*\{\n(.*?)\n\}", source, flags=re.S))
    assert all(fn not in body for fn, body in body_of.items())  # no recursion
    assert f"{name}_rhs(" in body_of[f"{name}_increment"]
    # the fused steps: one program of their own, no rhs, no increment and no _clamp (selections)
    for step in ("step", "step_compensated"):
        fused = body_of[f"{name}_{step}"]
        assert set(re.findall(rf"\b{name}_(\w+)\(", fused)) == {"inputs_ok", "hold"}
    assert f"{name}_rhs(" not in body_of[f"{name}_prepare"]
    for step in ("step_rk4", "step_rk4_compensated"):
        assert f"{name}_increment(" in body_of[f"{name}_{step}"]
    # arrays have constant sizes only (no VLA)
    declared = re.findall(r"^ +(?:float|double) ([^=;(]*);", source, flags=re.M)
    dims = {d for decl in declared for d in re.findall(r"\[(\w+)\]", decl)}
    # (NX and NSTEPS: the exact step's update is unrolled, so it needs no array of its own)
    assert dims == {f"{name.upper()}_{key}" for key in ("NX", "NSTEPS")}


@pytest.mark.parametrize("float_build", [False, True], ids=["double", "float"])
def test_five_steps_need_no_math_library(float_build, cc):
    """N = 5 steps take 1/b_hat_m^5: printed as a product, not pow()/powf(), so the C includes
    only its own header and links bare-metal (the footprint's -nostdlib link failed on powf)."""
    shape = Shape(5, 5, 0)
    name = name_of(shape, float_build)
    source = c_files(shape, float_build)[f"{name}.c"]
    assert re.findall(r"#include .*", source) == [f'#include "{name}.h"']
    assert not re.search(r"\bpowf?\(", source)
    compare_with_numpy(shape, c_controller(shape, cc, float_build), 1e-4 if float_build else 1e-12)


@pytest.mark.parametrize("flag", ["-ffast-math", "-Ofast", "-ffinite-math-only"])
def test_a_fast_math_build_is_refused(flag, cc, tmp_path):
    """-ffast-math folded the guards' v - v == 0 and the compensated sums away: the C took a
    NaN y, check_params passed a NaN gain. The .c now refuses to compile so; it compiles
    without the flag."""
    shape = Shape(2, 1, 1)
    name = name_of(shape)
    for file, text in c_files(shape).items():
        (tmp_path / file).write_text(text)
    def compile_with(*flags: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([cc, *STRICT_FLAGS, *flags, "-fsyntax-only", f"{name}.c"],
                              cwd=tmp_path, capture_output=True, text=True)  # fmt: skip
    assert compile_with().returncode == 0
    refused = compile_with(flag)
    assert refused.returncode != 0 and "needs IEEE arithmetic" in refused.stderr


def test_float_build_has_no_double_anywhere():
    shape = Shape(4, 1, 3)
    name = name_of(shape, True)
    files = c_files(shape, True)
    assert not any("double" in text for text in files.values())
    code = re.sub(r"/\*.*?\*/", "", files[f"{name}.c"], flags=re.S)
    literals = re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?F?)", code)
    assert literals and all(lit.endswith("F") for lit in literals)


def test_unused_parameters_are_voided_not_warned():
    source = c_files(Shape(4, 1, 0))[f"{name_of(Shape(4, 1, 0))}.c"]
    init = source[source.index("_init_chain(const"):]
    init = init[:init.index("\n}")]
    for arg in ("P", "y", "yr", "q"):  # k = 0: init_chain is a copy of x
        assert f"(void){arg};" in init
    assert "(void)x;" not in init


def test_the_driver_times_every_step_it_names(requires_cc, tmp_path):
    """``make bench``'s timing mode (bench_step): each function of TIMED runs under the sanitizers
    and gives one positive figure per round; another name is one DriverError."""
    shape = Shape(2, 1, 1)
    exe = sanitized_driver(c_files(shape), name_of(shape), tmp_path, requires_cc)
    P, cases = inputs(shape)
    for fn in TIMED:
        ns = time_calls(exe, shape, P, cases, 50, fn)
        assert len(ns) > 0 and all(t > 0 for t in ns), fn
    with pytest.raises(DriverError, match="step_compensated"):
        time_calls(exe, shape, P, cases, 50, "init_chain")

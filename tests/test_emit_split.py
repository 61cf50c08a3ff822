"""C functions split into parts (darcgen.emit.c99_backend.CHUNK_OPS, PART_OPS): the split C
compiles with gcc and clang, equals the NumPy module and the unsplit C, runs clean under
ASan/UBSan, and no emitted function holds more operations than a part may."""

from __future__ import annotations

import functools
import re

import numpy as np
import pytest
from emit_support import (
    SANITIZE_ENV,
    compare_with_numpy,
    design,
    inputs,
    reference,
    relative_error,
    sanitized_driver,
)

from darcgen.build.compiler import FLOAT_FLAGS, STRICT_FLAGS
from darcgen.build.ctypes_controller import CController
from darcgen.build.driver import run_cases
from darcgen.emit import build_programs, c99_backend, render
from darcgen.shape import Shape
from darcgen.symbolic import count_ops

#: Mid-size: (4,1,3)'s rhs and law (about 2,500 operations each) become several parts.
SHAPE = Shape(4, 1, 3)
LIMIT = 400

#: Arithmetic, comparison and logic operators of the emitted C.
_OPERATOR = re.compile(r"\|\||&&|[<>=!]=|[-+*/?<>]")
_LITERAL = re.compile(r"\b\d+(\.\d*)?([eE][-+]?\d+)?F?\b")
_FUNCTION = re.compile(r"^(?:static )?(?:\w+_NOINLINE )?(?:void|double|float|int) "
                       r"(\w+)\((.*?)\)\n\{\n(.*?)^\}", re.M | re.S)  # fmt: skip
_CONTRACT = ("rhs", "law", "init_chain")


@functools.cache
def split_files(float_build: bool = False, limit: int = LIMIT) -> dict[str, str]:
    name = _name(float_build, limit)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(c99_backend, "CHUNK_OPS", limit)
        mp.setattr(c99_backend, "PART_OPS", limit)
        return render(design(SHAPE), name, "c", float_build=float_build)


def _name(float_build: bool, limit: int) -> str:
    return f"sp{limit}" + ("_f" if float_build else "")


def functions(text: str) -> dict[str, str]:
    """Function name -> body of every function defined in a C file (the template's layout:
    the signature ends with ')', then '{' and '}' alone on their lines)."""
    found = {m.group(1): m.group(3) for m in _FUNCTION.finditer(text)}
    assert found, "no function found: the layout of the C file changed"
    return found


def operators(body: str) -> int:
    """Operators in a function body's statements; comments, array indices, ``->`` and the
    signs of exponents left out."""
    code = re.sub(r"/\*.*?\*/", "", body, flags=re.S).replace("->", ".")
    code = re.sub(r"\[[^\]]*\]", "", code)
    return len(_OPERATOR.findall(_LITERAL.sub("0", code)))


def _controller(cc: str, float_build: bool) -> CController:
    flags = (*STRICT_FLAGS, "-O2", *(FLOAT_FLAGS if float_build else ()))
    return CController.from_sources(split_files(float_build), SHAPE, _name(float_build, LIMIT),
                                    cc=cc, flags=flags, float_build=float_build, harness=False)


def test_big_functions_are_split_into_parts():
    text = split_files()[f"{_name(False, LIMIT)}.c"]
    ops = {fn: p.op_count for fn, p in build_programs(design(SHAPE)).items()}
    for fn in ("rhs", "law"):
        parts = re.findall(rf"^static \w+ void {_name(False, LIMIT)}_{fn}_part(\d+)\(", text, re.M)
        assert len(parts) >= ops[fn] // LIMIT - 1, (fn, ops[fn], parts)
        assert f"Straight-line program of {ops[fn]} operations, run as {len(parts)} parts" in text


@pytest.mark.parametrize("float_build", [False, True], ids=["double", "float"])
def test_split_c_equals_numpy(cc, float_build):
    """Compiled with the strict flags (-Werror, float: -Wdouble-promotion); double to 1e-12."""
    compare_with_numpy(SHAPE, _controller(cc, float_build), 1e-4 if float_build else 1e-12)


def test_split_c_equals_unsplit_c(requires_cc):
    """The split changes where values live, not what is computed: the same bits."""
    unsplit = CController.from_sources(split_files(limit=0), SHAPE, _name(False, 0),
                                       cc=requires_cc, flags=(*STRICT_FLAGS, "-O0"),
                                       float_build=False, harness=False)  # fmt: skip
    split = CController.from_sources(split_files(), SHAPE, _name(False, LIMIT), cc=requires_cc,
                                     flags=(*STRICT_FLAGS, "-O0"), float_build=False,
                                     harness=False)  # fmt: skip
    P, cases = inputs(SHAPE)
    for c in cases:
        args = (c.x, c.y, c.yr, c.q, P)
        for got, want in zip(split.rhs(*args), unsplit.rhs(*args), strict=True):
            np.testing.assert_array_equal(got, want)
        assert split.law(*args) == unsplit.law(*args)
        np.testing.assert_array_equal(split.init_chain(*args), unsplit.init_chain(*args))


def test_split_driver_runs_clean_under_sanitizers(requires_cc, tmp_path):
    """ASan + UBSan: the scratch array is big enough for every slot a part writes."""
    exe = sanitized_driver(split_files(), _name(False, LIMIT), tmp_path, requires_cc)
    P, cases = inputs(SHAPE)
    results = run_cases(exe, SHAPE, P, cases, env=SANITIZE_ENV)
    for c, got in zip(cases, results, strict=True):
        for key, want in reference(SHAPE, c, P).items():
            assert relative_error(got[key], want) <= 1e-12, key


def test_no_emitted_function_exceeds_the_part_size():
    """Counted in the C text: no function has more operators than LIMIT plus a tenth for what
    printing adds (x**3 is one operation, x*x*x two operators; 1 % over a whole program), and
    the split adds or drops none (a part shared by the two fused steps counted for each)."""
    program = build_programs(design(SHAPE))
    biggest = max(count_ops([a.expr]) for p in program.values() for a in p.assignments)
    assert biggest < LIMIT  # so that every part can keep to LIMIT
    split = functions(split_files()[f"{_name(False, LIMIT)}.c"])
    unsplit = functions(split_files(limit=0)[f"{_name(False, 0)}.c"])
    widen = max(operators(unsplit[f"{_name(False, 0)}_{fn}"]) / program[fn].op_count
                for fn in _CONTRACT)  # fmt: skip
    assert 1 <= widen < 1.05
    for fn, body in split.items():
        assert operators(body) <= 1.1 * LIMIT, fn
    # a part counts once per function that calls it (the fused steps share theirs)
    callers = {fn: sum(f"{fn}(" in body for body in split.values()) for fn in split}
    assert sum(operators(body) * (callers[fn] if "_part" in fn else 1)
               for fn, body in split.items()) == sum(map(operators, unsplit.values()))  # fmt: skip


def test_an_unsplit_program_has_no_parts():
    """CHUNK_OPS = 0 (how bench_emit measures the unsplit file): no part, no scratch array, no
    NOINLINE macro, as the C was before the split existed."""
    text = split_files(limit=0)[f"{_name(False, 0)}.c"]
    assert "_part" not in text and "NOINLINE" not in text
    assert not re.search(r"^\s+(double|float) w\[", text, re.M)  # no scratch declaration


def test_values_cross_parts_where_they_are_computed_and_used():
    """A value a later part reads is stored right after its assignment, and a part loads it
    right before the first statement that reads it (the run of loads before that assignment,
    or before the outputs): no value is live across a part for a load at its top or a store
    at its end."""
    split = functions(split_files()[f"{_name(False, LIMIT)}.c"])
    stores = loads = 0
    for body in split.values():
        lines = [line.strip() for line in body.splitlines() if line.strip()]
        for j, line in enumerate(lines):
            if store := re.fullmatch(r"w\[\d+\] = (\w+);", line):
                assert re.match(rf"const \w+ {store.group(1)} = ", lines[j - 1]), line
                stores += 1
            elif load := re.fullmatch(r"const \w+ (\w+) = w\[\d+\];", line):
                # the next assignment, or the outputs when the loads precede those (the fused
                # step's outputs are locals out_*)
                rest = [x for x in lines[j + 1:] if not re.search(r"= w\[\d+\];$", x)]
                end = next((i for i, x in enumerate(rest)
                            if x.startswith("const ") and not re.match(r"const \w+ out_", x)),
                           len(rest))  # fmt: skip
                user = " ".join(rest[: end + 1])
                assert re.search(rf"\b{load.group(1)}\b", user), (line, user[:200])
                loads += 1
    assert stores > 0 and loads >= stores

"""Gains fixed at 0 in the law (``derive(..., zero=...)``, method.md §3.6): the shorter program
equals the general one wherever those gains are 0, in NumPy and in C, and P with such a gain
nonzero is refused by Python and by the C guard alike."""

from __future__ import annotations

import types
from pathlib import Path

import numpy as np
import pytest
from emit_support import inputs, module, relative_error

from darcgen.build.compiler import STRICT_FLAGS
from darcgen.build.ctypes_controller import CController
from darcgen.certificates import ZERO_GAINS, check_zero, validate
from darcgen.cli.main import main
from darcgen.design import derive
from darcgen.discretization import discretization
from darcgen.emit import render
from darcgen.exceptions import ParameterError
from darcgen.shape import Shape

SHAPES = [Shape(2, 1, 1), Shape(4, 1, 3), Shape(3, 1, 1, p=1, l=1)]
SETS = [("kappa",), ZERO_GAINS]


def _module(shape: Shape, zero: tuple[str, ...]) -> types.ModuleType:
    name = f"z_{shape.tag}"
    mod = types.ModuleType(name)
    text = render(derive(shape, zero=zero), name, "numpy")[f"{name}.py"]
    exec(compile(text, f"{name}.py", "exec"), mod.__dict__)
    return mod


def _zeroed(shape: Shape, P: np.ndarray, zero: tuple[str, ...]) -> np.ndarray:
    P = P.copy()
    for key in zero:
        P[shape.param_slices[key]] = 0.0
    return P


@pytest.mark.parametrize("zero", SETS, ids=["kappa", "all"])
@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.tag)
def test_fixed_law_equals_the_general_one_where_those_gains_are_zero(shape, zero):
    general, fixed = module(shape), _module(shape, zero)
    P0, cases = inputs(shape)
    P = _zeroed(shape, P0, zero)
    for c in cases:
        args = (c.x, c.y, c.yr, c.q, P)
        D = discretization(shape, P, c.dt)
        for fn, extra in (("rhs", ()), ("law", ()), ("init_chain", ()), ("step", (D,))):
            want, got = getattr(general, fn)(*args, *extra), getattr(fixed, fn)(*args, *extra)
            pairs = zip(want, got, strict=True) if isinstance(want, tuple) else [(want, got)]
            for w, g in pairs:
                assert relative_error(np.atleast_1d(g), np.atleast_1d(w)) <= 1e-12, fn
    d_general, d_fixed = derive(shape), derive(shape, zero=zero)
    assert d_fixed.zero == check_zero(zero)
    assert d_fixed.op_count("law") < d_general.op_count("law")  # the terms are gone
    # where the gains are not 0, the two laws differ (the fixed one does leave them out)
    c = cases[0]
    bumped = P0.copy()
    for key in zero:
        bumped[shape.param_slices[key]] = 0.01
    assert general.law(c.x, c.y, c.yr, c.q, bumped) != fixed.law(c.x, c.y, c.yr, c.q, bumped)


@pytest.mark.parametrize("shape", [Shape(2, 1, 1), Shape(3, 1, 1, p=1, l=1)],
                         ids=lambda s: s.tag)  # fmt: skip
def test_fixed_c_equals_numpy_and_guards_the_fixed_gains(shape, tmp_path: Path):
    zero = ("g", "kappa")
    name = f"z_{shape.tag}"
    files = render(derive(shape, zero=zero), name, "c")
    assert "Gains fixed at 0 in the law: g, kappa" in files[f"{name}.c"]
    assert "--zero g,kappa" in files[f"{name}.c"]
    ctl = CController.from_sources(files, shape, name, flags=(*STRICT_FLAGS, "-O2"),
                                   harness=False)  # fmt: skip
    fixed = _module(shape, zero)
    P0, cases = inputs(shape)
    P = _zeroed(shape, P0, zero)
    assert ctl.check_params(P) == 0
    validate(shape, P, zero)
    for c in cases:
        np.testing.assert_allclose(ctl.law(c.x, c.y, c.yr, c.q, P),
                                   fixed.law(c.x, c.y, c.yr, c.q, P), rtol=1e-12)  # fmt: skip
    for key in zero:
        bad = P.copy()
        bad[shape.param_slices[key].start] = 1e-3
        assert ctl.check_params(bad) == 3  # EGAIN, as for any gain out of its range
        with pytest.raises(ParameterError, match=f"{key} must be 0"):
            validate(shape, bad, zero)


def test_only_damping_and_robust_gains_can_be_fixed():
    assert check_zero(["kappa", "g", "kappa"]) == ("g", "kappa")
    assert check_zero("d") == ("d",)
    for bad in (["gamma"], ["f"], ["kappa", "k_obs"]):
        with pytest.raises(ParameterError, match="only the gains w, delta, g, kappa, d"):
            derive(Shape(2, 1, 0), zero=bad)


def test_cli_generate_zero(tmp_path: Path, capsys):
    out = tmp_path / "gen"
    assert main(["--order", "2", "--rel-degree", "1", "--zero", "kappa,d", "--lang", "c",
                 "--name", "zk", "--out", str(out)]) == 0  # fmt: skip
    text = (out / "zk.c").read_text()
    assert "--zero d,kappa" not in text and "--zero kappa,d" in text  # ZERO_GAINS order
    assert "P->kappa[i] != 0" in text
    bad = tmp_path / "bad"
    assert main(["--order", "2", "--rel-degree", "1", "--zero", "gamma", "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "gamma" in err[0]
    assert not bad.exists()

"""The public API raises only darcgen's own exceptions for bad arguments (issue 10, defect 8):
an ArgumentError (also a TypeError) naming the parameter for a wrong type, the stage's own
error for a wrong value, a FileError (also an OSError) for a file that cannot be had."""

from __future__ import annotations

import errno

import control
import numpy as np
import pytest
from test_case import BASE

import darcgen
from darcgen import ArgumentError, DarcgenError, FileError, Shape

OK = Shape(2, 1, 0)
P = np.ones(OK.np)
PLANT = control.tf([1.0], [1.0, 3.0, 2.0])
IMPROPER = control.tf([1.0, 2.0, 3.0], [1.0, 1.0])  # control.ss: a bare ValueError
MIMO = control.tf([[[1.0], [1.0]], [[1.0], [2.0]]],  # 2 x 2: ControlMIMONotImplemented
                  [[[1.0, 1.0], [1.0, 2.0]], [[1.0, 3.0], [1.0, 4.0]]])


@pytest.fixture(scope="module")
def design():
    return darcgen.derive(OK)


@pytest.fixture(scope="module")
def controller():
    return darcgen.build_controller(OK, "api_errors", prefer="numpy")


#: label -> call(design, controller); each was a builtin exception (or no error) before.
BAD_CALLS = {
    "Shape(4, 1, p=10**6)": lambda d, c: Shape(4, 1, 0, 10**6, 0),
    "derive('x')": lambda d, c: darcgen.derive("x"),
    "derive(None)": lambda d, c: darcgen.derive(None),
    "derive((4, 1, 0))": lambda d, c: darcgen.derive((4, 1, 0)),
    "derive(ok, progress=3)": lambda d, c: darcgen.derive(OK, progress=3),
    "derive(ok, 1, 2)": lambda d, c: darcgen.derive(OK, 1, 2),
    "derive(shape=ok, bogus=1)": lambda d, c: darcgen.derive(shape=OK, bogus=1),
    "render(None, 'x')": lambda d, c: darcgen.render(None, "x"),
    "render('d', 'x')": lambda d, c: darcgen.render("d", "x"),
    "render(d, 3)": lambda d, c: darcgen.render(d, 3),
    "render(d, 'x', [1])": lambda d, c: darcgen.render(d, "x", [1]),
    "render(d, 'x', None)": lambda d, c: darcgen.render(d, "x", None),
    "render(d, 'x', command=5)": lambda d, c: darcgen.render(d, "x", ["numpy"], command=5),
    "write(None, out)": lambda d, c: darcgen.write(None, "/nonexistent/out"),
    "write({'a': 1}, out)": lambda d, c: darcgen.write({"a": 1}, "/nonexistent/out"),
    "write({'a': 'x'}, None)": lambda d, c: darcgen.write({"a": "x"}, None),
    "write({'a': 'x'}, 5)": lambda d, c: darcgen.write({"a": "x"}, 5),
    "write('abc', out)": lambda d, c: darcgen.write("abc", "/nonexistent/out"),
    "certify(None, P)": lambda d, c: darcgen.certify(None, P),
    "certify(ok, 'abc')": lambda d, c: darcgen.certify(OK, "abc"),
    "certify('x', P)": lambda d, c: darcgen.certify("x", P),
    "reduce(plant, '2')": lambda d, c: darcgen.reduce(PLANT, "2"),
    "build_controller(None, 'x')": lambda d, c: darcgen.build_controller(None, "x"),
    "build_controller(ok, None)": lambda d, c: darcgen.build_controller(OK, None),
    "load_controller(5)": lambda d, c: darcgen.load_controller(5),
    "load_controller(missing.py)": lambda d, c: darcgen.load_controller("/nonexistent.py",
                                                                        shape=OK, name="x"),
    "load_controller(c_sources=5)": lambda d, c: darcgen.load_controller(c_sources=5),
    "load_case(None)": lambda d, c: darcgen.load_case(None),
    "load_case(5)": lambda d, c: darcgen.load_case(5),
    "load_case('a\\0b')": lambda d, c: darcgen.load_case("a\0b"),
    "load_case('/dev/zero')": lambda d, c: darcgen.load_case("/dev/zero"),
    "simulate(None, None, P, 1, 0.1)": lambda d, c: darcgen.simulate(None, None, P, 1.0, 0.1),
    "simulate(.., 1e9, 1e-9)": lambda d, c: darcgen.simulate(PLANT, c, P, 1e9, 1e-9),
    "simulate(.., '1', 0.1)": lambda d, c: darcgen.simulate(PLANT, c, P, "1", 0.1),
    "simulate(plant, 'ctl', ..)": lambda d, c: darcgen.simulate(PLANT, "ctl", P, 1.0, 0.1),
    "simulate(.., True, 0.1)": lambda d, c: darcgen.simulate(PLANT, c, P, True, 0.1),
    "simulate(improper tf, ..)": lambda d, c: darcgen.simulate(IMPROPER, c, P, 1.0, 0.1),
    "simulate(2x2 tf, ..)": lambda d, c: darcgen.simulate(MIMO, c, P, 1.0, 0.1),
    "simulate(.., P='abc', ..)": lambda d, c: darcgen.simulate(PLANT, c, "abc", 1.0, 0.1),
    "simulate(.., x0=[[1], [2, 3]])": lambda d, c: darcgen.simulate(PLANT, c, P, 1.0, 0.1,
                                                                    x0=[[1.0], [2.0, 3.0]]),
    "certify(.., P='abc')": lambda d, c: darcgen.certify(OK, "abc"),
    "certify(.., P=[[1], [2, 3]])": lambda d, c: darcgen.certify(OK, [[1.0], [2.0, 3.0]]),
    "reduce(improper tf, 1)": lambda d, c: darcgen.reduce(IMPROPER, 1),
    "reduce(2x2 tf, 1)": lambda d, c: darcgen.reduce(MIMO, 1),
}  # fmt: skip


@pytest.mark.parametrize("label", BAD_CALLS)
def test_bad_call_raises_a_darcgen_error(design, controller, label):
    with pytest.raises(DarcgenError) as info:
        BAD_CALLS[label](design, controller)
    assert str(info.value)  # a message, not a bare class


def test_argument_error_names_function_parameter_and_type(controller):
    with pytest.raises(ArgumentError, match=r"derive\(\): shape must be Shape .*got str 'x'"):
        darcgen.derive("x")
    with pytest.raises(TypeError):  # still the builtin a caller may already catch
        darcgen.derive(None)
    with pytest.raises(ArgumentError, match=r"render\(\): langs .* got list \[1\]"):
        darcgen.render(darcgen.derive(OK), "x", [1])
    with pytest.raises(ArgumentError, match="unexpected keyword argument 'bogus'"):
        darcgen.derive(shape=OK, bogus=1)
    # an ArrayLike parameter is named as one, not as NumPy's private protocols (it said
    # 'must be _Buffer or _SupportsArray or _NestedSequence or complex or bytes or str or ...')
    with pytest.raises(ArgumentError) as info:
        darcgen.simulate(PLANT, controller, None, 1.0, 0.1)
    assert str(info.value).startswith("simulate(): P must be array_like (an ndarray, a number "
                                      "or a list of numbers) (with items")


def test_file_error_keeps_errno_and_file_name():
    with pytest.raises(FileError) as info:
        darcgen.load_controller("/nonexistent.py", shape=OK, name="x")
    assert isinstance(info.value, OSError) and info.value.errno == errno.ENOENT
    assert info.value.filename == "/nonexistent.py"


def test_good_calls_pass_the_checks(tmp_path, design):
    assert "x.py" in darcgen.render(design, "x", ["numpy"])  # a list where Sequence[str] is asked
    (tmp_path / "c.toml").write_text(BASE)
    model = darcgen.load_case(tmp_path / "c.toml").build()  # a Path where str | PathLike is
    assert darcgen.certify(model.shape, model.P).checks
    ctl = darcgen.build_controller(model.shape, "api_good", prefer="numpy")
    result = darcgen.simulate(model.truth, ctl, list(model.P), 1, 1e-3)  # int and list pass
    assert result.time[-1] == pytest.approx(1.0)


def test_shape_takes_numpy_integers():
    """An order read off an array (np.int64) is an integer: it was refused as 'n must be an
    integer, got np.int64(4)'; stored as int, the shape equals and hashes as the plain one."""
    shape = Shape(np.int64(4), np.int32(1), k=np.uint8(1))
    assert shape == Shape(4, 1, 1) and hash(shape) == hash(Shape(4, 1, 1))
    assert all(type(v) is int for v in shape.as_dict().values())
    with pytest.raises(darcgen.ShapeError, match="must be an integer"):
        Shape(np.float64(4.0), 1)


def test_certify_takes_p_as_simulate_does():
    """P as a list of numbers (array_like, as simulate takes it) gives the array's report."""
    from darcgen.cases import CASES_DIR

    model = darcgen.load_case(CASES_DIR / "vcm.toml").build()
    plain = darcgen.certify(model.shape, model.P)
    listed = darcgen.certify(model.shape, [float(v) for v in model.P])
    assert [c.certified for c in listed.checks] == [c.certified for c in plain.checks]
    assert [c.detail for c in listed.checks] == [c.detail for c in plain.checks]

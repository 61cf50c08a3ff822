"""Fuzzing the limits (issue 10): shape and study flags, extreme case files, the public API.

Three kinds of input, each run against the rule "one clean ending": the command line ends with
exit 0, 1 or 2 and a stderr that is empty or one ``error:`` line (``stale:`` lines for
``--check``), and an --out directory that is absent or complete; the API returns or raises a
DarcgenError. The expensive stages (derivation, rendering, the VCM study, the closed loop) are
stubbed as in test_fuzz_case, so what runs is the validation in front of them. Examples: 800 +
600 + 600 = 2000 with CI=true, an eighth of that locally.
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from pathlib import Path
from typing import Any

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_fuzz_case import _expected, _mutate, _toml, stubbed  # noqa: F401 - a fixture

import darcgen
import darcgen.cli.generate as generate_command
import darcgen.cli.show as show_command
import darcgen.cli.vcm as vcm_command
from darcgen.cli import main
from darcgen.exceptions import DarcgenError

CI = os.environ.get("CI") == "true"


def fuzz(examples: int) -> settings:
    """``examples`` under CI, an eighth locally; no deadline (the machine is shared)."""
    return settings(max_examples=examples if CI else examples // 8, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])  # fmt: skip


def run_cli(args: list[str]) -> tuple[int, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main(args)
    return rc, stderr.getvalue()


def assert_clean(rc: int, err: str, check: bool = False) -> None:
    assert rc in (0, 1, 2), (rc, err)
    assert "Traceback" not in err
    lines = err.splitlines()
    if rc == 2:
        assert len(lines) == 1 and lines[0].startswith("error: "), err
    else:
        assert all(check and line.startswith("stale: ") for line in lines), err


# -- 1. shape and study flags ------------------------------------------------------------------


class _FakeDesign:
    derive_seconds = 0.0

    def __init__(self, shape: darcgen.Shape, zero: tuple[str, ...] = ()) -> None:
        self.shape, self.zero = shape, zero

    def op_count(self, function: str) -> int:
        return 1


def _fake_render(design: Any, name: str, langs: Any, **options: Any) -> dict[str, str]:
    return {f"{name}.py": "# stub\n"}


def _fake_study(out: Any, samples: int, workers: Any, **options: Any) -> dict[str, Any]:
    summary = {"e_M_um": 0.0, "L2_e_um": 0.0, "L2_u_V": 0.0}
    mc = {"controller": "k1", "samples": samples, "unstable": 0, "typical": summary,
          "p90": summary, "worst": summary}
    return {"runs": [], "sampled_runs": [], "elapsed_s": 0.0, "monte_carlo": mc,
            "monte_carlo_sampled": mc | {"seeks": []},
            "baseline": {"ts_s": 25e-6, "stable": True, **summary,
                         "monte_carlo": {"samples": 2 * samples, "unstable": 0,
                                         "worst": summary}}}  # fmt: skip


@pytest.fixture
def stubbed_shapes(monkeypatch: pytest.MonkeyPatch) -> None:
    for module in (generate_command, show_command):
        monkeypatch.setattr(module, "derive", _FakeDesign)
    monkeypatch.setattr(generate_command, "render", _fake_render)
    monkeypatch.setattr(show_command, "equations", lambda design: [])
    monkeypatch.setattr(vcm_command.vcm, "run", _fake_study)


numbers_text = st.one_of(st.integers(-3, 12).map(str), st.sampled_from(
    ["0", "-1", "100000", "1" * 400, "1" * 5000, "1e308", "nan", "", "x", "4.5", "0x10"]))
flag_values = st.one_of(numbers_text, st.sampled_from(
    ["_", "a__b", "ctl", "9lives", "int", "numpy", "c", "numpy,c,md", "cobol", "\0"]),
    st.text(max_size=4))  # fmt: skip
flags = st.sampled_from(["--order", "--rel-degree", "--dynamic-order", "--disturbance-basis",
                         "--disturbance-degree", "--name", "--lang", "--float", "--check",
                         "--force", "--step", "--latex", "--seed", "--samples", "--workers",
                         "--no-figures", "--quiet", "--bogus", "--help"])  # fmt: skip
tokens = st.lists(st.one_of(flags, flag_values), max_size=8)
base_args = st.sampled_from([[], ["--order", "4", "--rel-degree", "1"],
                             ["--order", "10", "--rel-degree", "1"]])  # fmt: skip


@fuzz(800)
@given(command=st.sampled_from(["generate", "show", "vcm", None]), base=base_args, extra=tokens)
def test_fuzz_shape_and_study_flags(stubbed_shapes: None, command: str | None, base: list[str],
                                    extra: list[str]) -> None:  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        head = [command] if command else []
        tail = ["--out", str(out)] if command != "show" else []
        args = [*head, *(base if command != "vcm" else []), *extra, *tail]
        rc, err = run_cli(args)
        assert_clean(rc, err, check="--check" in extra)
        if command in (None, "generate") and rc == 0 and out.exists():
            assert len(list(out.iterdir())) == 1  # the one stub file: the set is complete
        if rc == 2:
            assert not out.exists()


# -- 2. case files with values past the limits -------------------------------------------------
def _nested(depth: int) -> list[Any]:
    value: list[Any] = []
    for _ in range(depth):
        value = [value]
    return value


extreme = st.one_of(
    st.integers(15, 450).map(lambda k: 10**k),
    st.sampled_from([1e99, 1e100, 1e101, 1e308, -1e308, 5e-324, 0.0]),
    st.integers(1, 40).map(_nested),
    st.integers(0, 3000).map(lambda size: [1.0] * size),
    st.integers(0, 100).map(lambda size: [[-1.0, 1.0]] * size),
    st.sampled_from(["a\0b", "/dev/zero", "/dev/null", "/", "missing.toml", "self.toml"]),
)
extreme_mutations = st.lists(st.tuples(st.just("set"), st.sampled_from(
    ["plant", "reference", "gains", "simulation", "box", "case", "design", "disturbance"]),
    st.sampled_from(["poles", "gain", "num", "den", "height", "time", "prefilter_order",
                     "bandwidth", "w_scale", "f", "horizon", "dt", "samples", "seed",
                     "relative", "extends", "k", "cos_terms", "kind"]), extreme),
    min_size=1, max_size=3)  # fmt: skip


@pytest.mark.usefixtures("stubbed")
@fuzz(600)
@given(base=st.integers(0, 1), muts=extreme_mutations,
       command=st.sampled_from(["design", "simulate", "montecarlo"]))  # fmt: skip
def test_fuzz_case_past_the_limits(base: int, muts: list[tuple[Any, ...]], command: str) -> None:
    data = _mutate(base, muts)
    with tempfile.TemporaryDirectory() as tmp:
        case = Path(tmp) / "self.toml"
        case.write_text(_toml(data), encoding="utf-8", errors="surrogatepass")
        out = Path(tmp) / "out"
        extra = ["--jobs", "1"] if command == "montecarlo" else []
        rc, err = run_cli([command, str(case), "--out", str(out), *extra])
        assert_clean(rc, err)
        if rc == 2:
            assert not out.exists()
        else:
            name = data.get("case", {}).get("name", "self")
            assert {p.name for p in out.iterdir()} == _expected(command, name)


# -- 3. the public API -------------------------------------------------------------------------

POOL_SIZE = 36
FUNCTIONS = ["Shape", "derive", "render", "write", "certify", "reduce", "build_controller",
             "load_controller", "simulate", "load_case"]  # fmt: skip


@pytest.fixture(scope="module")
def pool(tmp_path_factory: pytest.TempPathFactory) -> list[Any]:
    """Arguments good and bad: every path in it lies in a temporary directory or is special."""
    tmp = tmp_path_factory.mktemp("api")
    shape = darcgen.Shape(2, 1, 0)
    controller = darcgen.build_controller(shape, "fuzz_api", prefer="numpy")
    return [None, 0, 1, 2, -1, 10**400, 1.5, float("nan"), float("inf"), 1e-3, 1e9, True, "",
            "x", "_", "\0", "numpy", "hankel", [], [1], ["c"], {}, {"a.py": "x"}, {"a": 1}, b"x",
            object(), shape, darcgen.Shape(1, 1, 0), np.ones(shape.np), np.ones(3), controller,
            control.tf([1.0], [1.0, 3.0, 2.0]), str(tmp / "out"), tmp, "/dev/zero",
            str(tmp / "missing.toml")]  # fmt: skip


@fuzz(600)
@given(function=st.sampled_from(FUNCTIONS),
       picks=st.lists(st.integers(0, POOL_SIZE - 1), max_size=5),
       keyword=st.one_of(st.none(), st.tuples(st.sampled_from(
           ["name", "prefer", "shape", "mode", "progress", "float_build", "bogus", "command"]),
           st.integers(0, POOL_SIZE - 1))))  # fmt: skip
def test_fuzz_public_api(pool: list[Any], function: str, picks: list[int],
                         keyword: tuple[str, int] | None) -> None:  # fmt: skip
    assert len(pool) == POOL_SIZE
    args = [pool[i] for i in picks]
    kwargs = {keyword[0]: pool[keyword[1]]} if keyword else {}
    try:
        getattr(darcgen, function)(*args, **kwargs)
    except DarcgenError:
        pass

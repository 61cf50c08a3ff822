"""Fuzzing the case-file commands: every run ends in success or one clean ``error:`` line.

Generated case files are mutations of a small valid case (keys deleted, values replaced by
anything TOML can hold, unknown keys, corrupted text) together with generated command lines.
The expensive stages of valid cases (derivation and rendering, the closed-loop run, the plot)
are replaced by stubs: they are tested elsewhere, and the fuzz test is about the validation
paths and the all-or-nothing output. Profiles: "ci" (2000 examples, used when CI=true) and
"dev" (200).
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import math
import os
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_case import BASE, BASIS_EDITS, BASIS_TABLE, case_text

import darcgen.cases.design as case_design
import darcgen.cases.runs as case_runs
import darcgen.cli.plots as plots
import darcgen.cli.simulate as simulate_command
from darcgen.cases.schema import _SCHEMA
from darcgen.cli import main
from darcgen.simulation import SimulationResult

settings.register_profile("ci", max_examples=2000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
settings.register_profile("dev", max_examples=200, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
PROFILE = settings.get_profile("ci" if os.environ.get("CI") == "true" else "dev")

#: The valid cases the mutations start from: without and with a disturbance basis.
BASES: list[dict[str, dict[str, Any]]] = [
    tomllib.loads(BASE),
    tomllib.loads(case_text(BASIS_EDITS, BASIS_TABLE)),
]

scalars = st.one_of(
    st.integers(-3, 12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-20.0, 20.0),
    st.text(max_size=6),
    st.sampled_from(["hankel", "balanced", "septic", "step", "sampled", "modal", "ms", "auto"]),
    st.booleans(),
)
values = st.one_of(
    scalars,
    st.lists(st.one_of(st.floats(-10.0, 10.0), st.integers(-3, 3)), max_size=5),
    st.lists(st.lists(st.floats(-5.0, 5.0), max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=3), scalars, max_size=2),
)
tables = st.sampled_from(sorted(_SCHEMA))
keys = st.one_of(st.sampled_from(sorted({k for ks in _SCHEMA.values() for k in ks})),
                 st.text(min_size=1, max_size=6))  # fmt: skip
mutations = st.lists(st.one_of(
    st.tuples(st.just("delete"), tables, keys),
    st.tuples(st.just("set"), tables, keys, values),
    st.tuples(st.just("table"), tables, st.just(None)),
), max_size=3)  # fmt: skip
commands = st.sampled_from(["design", "simulate", "montecarlo"])
extra_args = st.lists(st.sampled_from(["--samples", "2", "0", "-1", "x", "--jobs", "1", "--bogus",
                                       "--float"]), max_size=3)  # fmt: skip


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_value(x)}" for k, x in v.items()) + "}"
    return "[" + ", ".join(_value(x) for x in v) + "]"


def _toml(data: dict[str, Any]) -> str:
    out = []
    for name, table in data.items():
        if not isinstance(table, dict):
            out.insert(0, f"{json.dumps(name)} = {_value(table)}")
            continue
        out.append(f"[{json.dumps(name)}]")
        out += [f"{json.dumps(k)} = {_value(v)}" for k, v in table.items()]
    return "\n".join(out) + "\n"


def _mutate(base: int, muts: list[tuple[Any, ...]]) -> dict[str, Any]:
    data = {name: dict(table) for name, table in BASES[base].items()}
    for op, table, key, *rest in muts:
        if op == "table":
            data.pop(table, None) if table in data else data.setdefault(table, {})
        elif op == "delete":
            data.get(table, {}).pop(key, None)
        else:
            data.setdefault(table, {})[key] = rest[0]
    return data


def _fake_run(model: Any, plant: Any = None, ctl: Any = None) -> SimulationResult:
    t = np.linspace(0.0, model.simulation().horizon, 5)
    zeros = np.zeros_like(t)
    return SimulationResult(time=t, y=zeros, u=zeros, yr=zeros, e=zeros,
                            z=np.zeros((model.shape.nsteps, t.size)),
                            theta_hat=np.zeros((model.shape.ntheta, t.size)), x=None,
                            stable=True, diverged_at=None, mode="sampled", dt=1.0)  # fmt: skip


_derived = functools.cache(case_design.derive)


@pytest.fixture
def stubbed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(case_design, "code_files",
                        lambda design, name: {f"{name}.py": "# stub\n"})
    monkeypatch.setattr(case_design, "derive", _derived)  # each shape derived once
    monkeypatch.setattr(case_runs, "run", _fake_run)
    monkeypatch.setattr(case_runs, "build_controller",
                        lambda shape, name, float_build=False, identify=None: None)
    monkeypatch.setattr(case_runs, "instability", lambda model, ctl, P, plant: -1.0)
    monkeypatch.setattr(simulate_command, "response_png", lambda model, res: b"\x89PNG stub")
    monkeypatch.setattr(plots, "png", lambda width, height, draw: b"\x89PNG stub")


def _expected(command: str, name: str) -> set[str]:
    if command == "design":
        suffixes = ("_params.h", "_float_params.h", "_params.json", "_certificates.txt")
        return {f"{name}.py"} | {name + s for s in suffixes}
    if command == "simulate":
        return {f"{name}_simulation{s}" for s in (".json", ".png", ".npz")}
    # the fake runs are stable, so the envelope is written too
    return {f"{name}_montecarlo{s}" for s in (".json", "_histograms.png", "_envelope.npz",
                                               "_envelope.png")}  # fmt: skip


@settings(PROFILE, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                          HealthCheck.too_slow])  # fmt: skip
@given(
    base=st.integers(0, len(BASES) - 1),
    muts=mutations,
    command=commands,
    extra=extra_args,
    garble=st.one_of(st.none(), st.tuples(st.integers(0, 400), st.text(max_size=3))),
)
def test_fuzz_case_cli(stubbed: None, base: int, muts: list[tuple[Any, ...]], command: str,
                       extra: list[str], garble: tuple[int, str] | None) -> None:  # fmt: skip
    text = _toml(_mutate(base, muts))
    if garble is not None:
        text = text[: garble[0]] + garble[1] + text[garble[0] :]
    with tempfile.TemporaryDirectory() as tmp:
        case = Path(tmp) / "f.toml"
        case.write_text(text, encoding="utf-8", errors="surrogatepass")
        out = Path(tmp) / "out"
        args = [command, str(case), "--out", str(out), *extra]
        if command == "montecarlo":
            args += ["--jobs", "1"]
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            rc = main(args)
        err = stderr.getvalue()
        assert "Traceback" not in err
        if rc == 2:
            assert err.startswith("error: ") and err.count("\n") == 1, err
            assert not out.exists()
        else:
            assert rc == 0, (rc, err)
            name = tomllib.loads(text).get("case", {}).get("name", "f")
            assert {p.name for p in out.iterdir()} == _expected(command, name)

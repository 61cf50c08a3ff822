"""The public Python API (``import darcgen``): every name resolves to the object of its module,
importing is cheap, and the README's example runs as written."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import darcgen

ROOT = Path(__file__).resolve().parent.parent

#: What the architecture issue asks the API to offer, at least.
REQUIRED = ["Shape", "derive", "render", "write", "load_case", "build_controller", "simulate",
            "reduce", "certify"]  # fmt: skip


def test_api_offers_the_pipeline():
    assert set(REQUIRED) <= set(darcgen.__all__)
    assert sorted(darcgen.__all__) == sorted(["__version__", *darcgen._API])


@pytest.mark.parametrize("name", [n for n in darcgen.__all__ if n != "__version__"])
def test_each_name_is_its_modules_object(name):
    module, attribute = darcgen._API[name]
    value, original = getattr(darcgen, name), getattr(importlib.import_module(module), attribute)
    assert (value.__wrapped__ if hasattr(value, "__wrapped__") and not isinstance(value, type)
            else value) is original  # fmt: skip  # a function comes with its argument check
    assert name in dir(darcgen)


def test_exceptions_share_one_root():
    for name in darcgen.__all__:
        value = getattr(darcgen, name)
        if isinstance(value, type) and issubclass(value, Exception):
            assert issubclass(value, darcgen.DarcgenError)


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'derivee'"):
        darcgen.derivee  # noqa: B018


_LOADED = """
import json, sys
import darcgen
{work}
print(json.dumps(sorted(m for m in sys.modules if m.startswith("darcgen"))))
"""


def _loaded_after(work: str) -> set[str]:
    """The darcgen modules a fresh interpreter holds after ``import darcgen`` and ``work``
    (how long that takes is bench/bench_import.py's figure, not a test's)."""
    out = subprocess.run([sys.executable, "-c", _LOADED.format(work=work)], capture_output=True,
                         text=True, check=True, timeout=300).stdout  # fmt: skip
    return set(json.loads(out))


def test_import_is_lazy():
    assert _loaded_after("") == {"darcgen", "darcgen._version"}


def test_whole_api_loads_the_pipeline_it_names():
    loaded = _loaded_after("for name in darcgen.__all__: getattr(darcgen, name)")
    assert {"darcgen.design", "darcgen.simulation", "darcgen.cases"} <= loaded
    assert not any(m.startswith("darcgen.cli") for m in loaded)  # the API needs no CLI


def readme_example() -> str:
    """The first python block of the README's "Python API" section."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Python API", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


@pytest.mark.slow
def test_readme_example_runs(tmp_path, monkeypatch, requires_cc):
    monkeypatch.chdir(tmp_path)
    code = readme_example()
    out = subprocess.run([sys.executable, "-c", code], check=True, timeout=600, cwd=tmp_path,
                         capture_output=True, text=True).stdout  # fmt: skip
    assert "alpha_2" in out and "completed max |e|" in out  # the law printed, the run stable
    assert sorted(p.name for p in (tmp_path / "out" / "api_k1").iterdir()) == [
        "vcm_k1.c", "vcm_k1.h", "vcm_k1.py"]


@pytest.mark.parametrize("case", ["darcgen/cases/vcm.toml", "examples/cases/stage.toml"])
def test_gain_parameters_give_the_case_loaders_P(case):
    """P from named gains without a case file is the P the case loader assembles from the same
    [gains], box and D(s) (the stage has a disturbance basis): one assembly, two doors."""
    model = darcgen.load_case(ROOT / case).build()
    sl = model.shape.param_slices
    d = None if model.case.basis is None else list(model.case.basis.d)
    P = darcgen.gain_parameters(model.shape, model.P[sl["theta_min"]], model.P[sl["theta_max"]],
                                dict(model.case.gains), d)  # fmt: skip
    np.testing.assert_array_equal(P, model.P)


def test_gain_parameters_refuse_what_the_law_cannot_run_with():
    shape = darcgen.Shape(2, 1, 1)
    lo, hi = [-2.0, -2.0, 0.5, 0.5], [2.0, 2.0, 1.5, 1.5]
    gains = {"observer_poles": [-1.0, -2.0], "w_scale": 0.1, "delta": 0.0, "gamma": [0.1] * 4,
             "f": [1.0, 1.0], "g": [0.0, 0.0], "kappa": [0.0, 0.0], "d": [0.0, 0.0],
             "r": [1.0, 1.0]}  # fmt: skip
    assert darcgen.gain_parameters(shape, lo, hi, gains).shape == (shape.np,)
    without_r = {k: v for k, v in gains.items() if k != "r"}
    for bad, box, rule in [
        (without_r, (lo, hi), "'r' is missing"),
        ({**gains, "k_obs": [3.0, 2.0]}, (lo, hi), "give one of 'observer_poles' and 'k_obs'"),
        ({**gains, "gain": 1.0}, (lo, hi), "unknown key 'gain'"),
        ({**gains, "f": [1.0, 1.0, 1.0]}, (lo, hi), r"gains\['f'\] must have N = 2 entries"),
        ({**gains, "r": [0.0, 1.0]}, (lo, hi), "r must be > 0"),
        (gains, (lo[:3], hi), "theta_min must have n_theta = 4 entries"),
        (gains, ([-2.0] * 4, [2.0] * 4), "b_m interval"),
    ]:  # fmt: skip
        with pytest.raises(darcgen.ParameterError, match=rule):
            darcgen.gain_parameters(shape, *box, bad)
    with pytest.raises(darcgen.ParameterError, match="d_lambda"):
        darcgen.gain_parameters(shape, lo, hi, gains, [1.0])  # no basis, so no D(s)
    with pytest.raises(darcgen.ArgumentError, match="gains must be Mapping"):
        darcgen.gain_parameters(shape, lo, hi, 5)


def test_montecarlo_and_tune_from_python(tmp_path):
    """The montecarlo and tune subcommands' work as API calls: a case's runs on its family,
    and a search of its [tune] space that leaves its state; samples < 1 is a ParameterError."""
    from test_case import case_text

    path = tmp_path / "t.toml"
    path.write_text(case_text(append=""))
    rows, summary, _ = darcgen.montecarlo(darcgen.load_case(path).build(), 3, 1)
    assert [r["index"] for r in rows] == [0, 1, 2] and summary["stable"] == 3
    with pytest.raises(darcgen.ParameterError, match="samples must be >= 1"):
        darcgen.montecarlo(darcgen.load_case(path).build(), 0, 1)
    state = tmp_path / "state.pkl"
    tuned = darcgen.tune(ROOT / "examples" / "cases" / "tune_third_order.toml", state, budget=8,
                         progress=False)  # fmt: skip
    assert state.is_file() and tuned.result.evaluations >= 8
    assert set(tuned.gains) >= {"f", "gamma", "r"}

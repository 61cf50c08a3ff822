"""The public Python API (``import darcgen``): every name resolves to the object of its module,
importing is cheap, and the README's example runs as written."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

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
    assert sorted(p.name for p in (tmp_path / "out" / "vcm_k1").iterdir()) == [
        "vcm_k1.c", "vcm_k1.h", "vcm_k1.py"]

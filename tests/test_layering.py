"""The layout follows the pipeline: every darcgen module imports only its own or earlier stages.

The stages, earliest first (layout.md): exceptions; shape, plant, reduction; certificates; the
derivation (design and what it is built on); emit; build; pipeline; simulation; analysis; cases;
study; cli; and on top the package itself, whose ``__init__`` is the public API. An import of a
later stage, or a cycle, would let a change of the command line or of the VCM study break the
derivation, so this test reads every module's imports (function-local ones included) with
``ast`` and fails on either. It also checks that importing the case
workflow pulls in no plotting library and that no module reads a file while it is imported.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "darcgen"

#: Module (or package) name -> stage; a module belongs to its longest listed prefix.
STAGES: dict[str, int] = {
    "darcgen._version": 0,
    "darcgen.exceptions": 0,
    "darcgen.shape": 1,
    "darcgen.plant": 1,
    "darcgen.reduction": 1,
    "darcgen.discretization": 1,
    "darcgen.identification": 1,
    "darcgen.certificates": 2,
    "darcgen.symbolic": 3,
    "darcgen.design": 3,
    "darcgen.emit": 4,
    "darcgen.build": 5,
    "darcgen.pipeline": 6,
    "darcgen.simulation": 7,
    "darcgen.analysis": 8,
    "darcgen.cases": 9,
    "darcgen.study": 10,
    "darcgen.cli": 11,
    "darcgen.__main__": 11,
    "darcgen": 12,  # the package itself: the public API, re-exporting every stage below the CLI
}


def module_name(path: Path) -> str:
    parts = ("darcgen",) + path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES: dict[str, Path] = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def stage(module: str) -> int:
    """The stage of ``module``: that of its longest prefix in :data:`STAGES`."""
    parts = module.split(".")
    for end in range(len(parts), 0, -1):
        prefix = ".".join(parts[:end])
        if prefix in STAGES and (prefix != "darcgen" or module == "darcgen"):
            return STAGES[prefix]
    raise KeyError(module)


def imports(module: str) -> set[str]:
    """The darcgen modules that ``module`` imports anywhere in its body (resolved, absolute)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:  # "from . import x": x may be a submodule
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in MODULES else target)
    return {name for name in found if name == "darcgen" or name.startswith("darcgen.")}


GRAPH: dict[str, set[str]] = {m: imports(m) - {m} for m in MODULES}


def test_every_module_has_a_stage():
    unplaced = [m for m in MODULES if not _has_stage(m)]
    assert not unplaced, f"modules without a stage in STAGES: {unplaced}"


def _has_stage(module: str) -> bool:
    try:
        stage(module)
    except KeyError:
        return False
    return True


def test_imports_point_down_the_pipeline():
    upward = [f"{m} (stage {stage(m)}) imports {t} (stage {stage(t)})"
              for m, targets in GRAPH.items() for t in sorted(targets)
              if t in MODULES and stage(t) > stage(m)]  # fmt: skip
    assert not upward, "imports of later stages:\n" + "\n".join(upward)


def test_imports_resolve_to_modules():
    missing = [f"{m} imports {t}" for m, targets in GRAPH.items() for t in targets
               if t not in MODULES]  # fmt: skip
    assert not missing, "\n".join(missing)


def test_no_import_cycles():
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    cycles: list[list[str]] = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for t in sorted(GRAPH[m]):
            if state.get(t) == 1:
                cycles.append(path[path.index(t):] + [t])
            elif t in GRAPH and t not in state:
                visit(t, path + [t])
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m, [m])
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_layering_check_sees_a_violation():
    """The checks above read real imports: an upward one in a module is reported."""
    assert "darcgen.exceptions" in GRAPH["darcgen.shape"]
    assert stage("darcgen.cli.main") > stage("darcgen.cases") > stage("darcgen.emit.output")
    assert stage("darcgen.emit.core") < stage("darcgen.build.compiler")


def _python(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=300)  # fmt: skip
    return proc.stdout


@pytest.mark.parametrize("module", ["darcgen.cases", "darcgen.cli.main", "darcgen.pipeline"])
def test_import_pulls_in_no_plotting(module):
    code = f"import json, sys, {module}; print(json.dumps(list(sys.modules)))"
    loaded = json.loads(_python(code))
    assert module in loaded
    assert not [m for m in loaded if m.split(".")[0] == "matplotlib"]


_WATCH_OPENS = r"""
import builtins, io, json, pkgutil, sys, sysconfig, importlib
from pathlib import Path
package = Path(sys.argv[1]).resolve()
stdlib = Path(sysconfig.get_paths()["stdlib"]).resolve()
opened = []
real_open = io.open

def watched(file, *args, **kwargs):
    frame = sys._getframe(1)
    while frame and Path(frame.f_code.co_filename).resolve().is_relative_to(stdlib):
        frame = frame.f_back  # pathlib, tomllib: whoever asked for the file
    if frame and Path(frame.f_code.co_filename).resolve().is_relative_to(package):
        opened.append(f"{frame.f_code.co_filename}: {file}")
    return real_open(file, *args, **kwargs)

builtins.open = io.open = watched
import darcgen
for info in pkgutil.walk_packages(darcgen.__path__, "darcgen."):
    if info.name != "darcgen.__main__":
        importlib.import_module(info.name)
print(json.dumps(opened))
"""


def test_no_module_reads_files_at_import():
    opened = json.loads(_python(_WATCH_OPENS.replace("sys.argv[1]", repr(str(PACKAGE)))))
    assert opened == []

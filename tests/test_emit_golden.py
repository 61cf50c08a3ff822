"""Golden files of small designs, byte for byte: (2,1,1) in NumPy, C and markdown, its float C
build, and (3,1,1) with a disturbance basis (p = 1, l = 1).

On a difference the test shows a unified diff. After an intended change of the emitters,
``make update-golden`` (DARCGEN_UPDATE_GOLDEN=1) rewrites the files; review and commit the diff.
"""

from __future__ import annotations

import difflib
import os
from pathlib import Path

import pytest
from emit_support import design

from darcgen.emit import output_files, render
from darcgen.emit.core import cli_command
from darcgen.shape import Shape

#: name -> (shape, languages, float build)
GOLDEN_DESIGNS = {
    "darc_n2r1k1": (Shape(2, 1, 1), ["numpy", "c", "md"], False),
    "darc_n2r1k1_float": (Shape(2, 1, 1), ["c"], True),
    "darc_n3r1k1p1l1": (Shape(3, 1, 1, p=1, l=1), ["numpy", "c", "md"], False),
}
ROOT = Path(__file__).parent / "golden"
UPDATE = os.environ.get("DARCGEN_UPDATE_GOLDEN") == "1"
CASES = [(name, f) for name, (_, langs, _) in GOLDEN_DESIGNS.items()
         for f in output_files(name, langs)]  # fmt: skip


def _render(name: str) -> dict[str, str]:
    shape, langs, float_build = GOLDEN_DESIGNS[name]
    command = cli_command(shape, name, langs, float_build=float_build, out=f"tests/golden/{name}")
    return render(design(shape), name, langs, float_build=float_build, command=command)


@pytest.mark.parametrize(("name", "fname"), CASES, ids=[f"{n}/{f}" for n, f in CASES])
def test_matches_golden(name, fname):
    text = _render(name)[fname]
    path = ROOT / name / fname
    if UPDATE:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8", newline="\n")
    assert path.exists(), f"{path} is missing; run `make update-golden`"
    golden = path.read_text(encoding="utf-8")
    if golden != text:
        diff = "".join(difflib.unified_diff(
            golden.splitlines(keepends=True), text.splitlines(keepends=True),
            fromfile=f"golden/{name}/{fname}", tofile="rendered"))  # fmt: skip
        pytest.fail(f"{fname} differs from its golden file (make update-golden):\n{diff}")


def test_no_stray_golden_files():
    assert sorted(p.name for p in ROOT.iterdir()) == sorted(GOLDEN_DESIGNS)
    for name, (_, langs, _) in GOLDEN_DESIGNS.items():
        assert sorted(p.name for p in (ROOT / name).iterdir()) == sorted(output_files(name, langs))

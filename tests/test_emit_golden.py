"""Golden files of a small design (2,1,1): NumPy, C and markdown, byte for byte.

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

SHAPE = Shape(2, 1, 1)
NAME = "darc_n2r1k1"
LANGS = ["numpy", "c", "md"]
GOLDEN = Path(__file__).parent / "golden" / NAME
UPDATE = os.environ.get("DARCGEN_UPDATE_GOLDEN") == "1"


def _render() -> dict[str, str]:
    command = cli_command(SHAPE, NAME, LANGS, out=f"tests/golden/{NAME}")
    return render(design(SHAPE), NAME, LANGS, command=command)


@pytest.mark.parametrize("fname", output_files(NAME, LANGS))
def test_matches_golden(fname):
    text = _render()[fname]
    path = GOLDEN / fname
    if UPDATE:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8", newline="\n")
    assert path.exists(), f"{path} is missing; run `make update-golden`"
    golden = path.read_text(encoding="utf-8")
    if golden != text:
        diff = "".join(difflib.unified_diff(
            golden.splitlines(keepends=True), text.splitlines(keepends=True),
            fromfile=f"golden/{fname}", tofile="rendered"))  # fmt: skip
        pytest.fail(f"{fname} differs from its golden file (make update-golden):\n{diff}")


def test_no_stray_golden_files():
    assert sorted(p.name for p in GOLDEN.iterdir()) == sorted(output_files(NAME, LANGS))

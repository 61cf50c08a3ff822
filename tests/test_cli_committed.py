"""generated/ is current (make check-generated), and the check names what is stale."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from darcgen.cli import committed

REPO = Path(__file__).resolve().parent.parent


def test_committed_generated_files_are_current():
    """What `make check-generated` runs, as a fresh process from the repository root."""
    proc = subprocess.run([sys.executable, "-m", "darcgen.cli.committed", "--check"], cwd=REPO,
                          capture_output=True, text=True, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("up to date") == len(committed.COMMITTED)


@pytest.fixture
def copy(tmp_path, monkeypatch) -> Path:
    shutil.copytree(REPO / "generated", tmp_path / "generated",
                    ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    monkeypatch.chdir(tmp_path)
    return tmp_path / "generated"


def test_check_names_stale_missing_and_leftover_files(copy, capsys):
    (copy / "vcm_k1" / "vcm_k1.c").write_text("/* edited */\n")
    (copy / "vcm_k3" / "equations.md").unlink()
    (copy / "vcm_k1_float" / "vcm_k1_float.py").write_text("")  # no longer produced
    assert committed.main(["--check"]) == 1
    err = capsys.readouterr().err
    assert "generated/vcm_k1/vcm_k1.c: stale" in err
    assert "generated/vcm_k3/equations.md: missing" in err
    assert "generated/vcm_k1_float/vcm_k1_float.py: not produced by this command" in err
    assert "vcm_k0" not in err


def test_generate_rewrites_them_byte_for_byte(copy):
    shutil.rmtree(copy)
    assert committed.main([]) == 0
    for name in committed.COMMITTED:
        written, repo = copy / name, REPO / "generated" / name
        assert _files(written) == _files(repo)
        for fname in _files(written):
            assert (written / fname).read_bytes() == (repo / fname).read_bytes()
    assert committed.main(["--check"]) == 0


def _files(path: Path) -> list[str]:
    return sorted(p.name for p in path.iterdir() if p.name != "__pycache__")

"""The one atomic writer (darcgen.emit.output): text and bytes, a directory or a single file."""

from __future__ import annotations

import os

import pytest

from darcgen.emit import output
from darcgen.exceptions import OutputError


def test_write_tree_writes_text_and_bytes(tmp_path):
    out = tmp_path / "o"
    output.write_tree({"a.txt": "x\ny\n", "b.png": b"\x89PNG\r\n"}, out, ["a.txt", "b.png"])
    assert (out / "a.txt").read_bytes() == b"x\ny\n"
    assert (out / "b.png").read_bytes() == b"\x89PNG\r\n"
    output.write_tree({"a.txt": "z\n"}, out, ["a.txt", "b.png"])  # replaced as a whole
    assert sorted(os.listdir(out)) == ["a.txt"]


def test_write_file_replaces_one_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "results.json"
    target.write_text("old")
    output.write_file(target, "new\n")
    assert target.read_text() == "new\n"
    output.write_file(tmp_path / "fig.png", b"\x00\x01")
    assert (tmp_path / "fig.png").read_bytes() == b"\x00\x01"
    assert sorted(os.listdir(tmp_path)) == ["fig.png", "results.json"]
    assert oct(target.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def test_write_file_failure_is_an_output_error_and_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "r.txt"
    target.write_text("old")

    def broken(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(output.os, "replace", broken)
    with pytest.raises(OutputError, match="cannot write .*r.txt: No space left"):
        output.write_file(target, "new")
    assert target.read_text() == "old" and sorted(os.listdir(tmp_path)) == ["r.txt"]
    with pytest.raises(OutputError, match="cannot write to"):
        output.write_file(tmp_path / "missing" / "x.txt", "x")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask

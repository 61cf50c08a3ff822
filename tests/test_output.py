"""The one atomic writer (darcgen.emit.output): text and bytes, replaced as a whole
(transactions, locks, signals, modes and links: test_transactions.py)."""

from __future__ import annotations

import os

from darcgen.emit import output


def test_write_tree_writes_text_and_bytes(tmp_path):
    out = tmp_path / "o"
    output.write_tree({"a.txt": "x\ny\n", "b.png": b"\x89PNG\r\n"}, out, ["a.txt", "b.png"])
    assert (out / "a.txt").read_bytes() == b"x\ny\n"
    assert (out / "b.png").read_bytes() == b"\x89PNG\r\n"
    output.write_tree({"a.txt": "z\n"}, out, ["a.txt", "b.png"])  # replaced as a whole
    assert sorted(os.listdir(out)) == ["a.txt"]

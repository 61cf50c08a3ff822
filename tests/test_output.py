"""The one atomic writer (darcgen.emit.output): text and bytes, replaced as a whole
(transactions, locks, signals, modes and links: test_transactions.py)."""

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


@pytest.mark.parametrize("fname", ["../escape.txt", "a/b.txt", "..", ".", "", "nul\0.txt",
                                   "/abs.txt"])  # fmt: skip
def test_a_name_with_a_directory_part_is_refused_and_nothing_is_written(tmp_path, fname):
    out = tmp_path / "out"
    with pytest.raises(OutputError, match="plain name"):
        output.write_tree({"ok.txt": "x", fname: "y"}, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("below", ["run", "run/deeper"])
def test_an_out_below_a_file_names_the_file(tmp_path, below):
    """``--out notes.txt/run``: the nearest existing ancestor is a file, and the message says
    so and what to do (it said 'cannot write to .../run: File exists', or 'Not a directory'
    one level deeper), for write_tree as for check_writable, and the file is left alone."""
    notes = tmp_path / "notes.txt"
    notes.write_text("mine\n")
    for write in (lambda: output.write_tree({"a.txt": "x"}, notes / below),
                  lambda: output.check_writable(notes / below, ["a.txt"])):  # fmt: skip
        with pytest.raises(OutputError, match=f"{notes} is not a writable directory; choose "
                                              "another --out"):  # fmt: skip
            write()
    assert notes.read_text() == "mine\n" and sorted(os.listdir(tmp_path)) == ["notes.txt"]

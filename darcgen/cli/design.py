"""``darcgen design CASE``: derive from a case file; write code, C parameters, certificates.

Everything is computed in memory first, so an invalid case or a failed derivation leaves
nothing behind, and the output directory is replaced whole or left alone.
"""

from __future__ import annotations

import argparse

from ..cases.design import certificate_text, design_files, design_names
from ..emit.output import write_tree
from .common import add_case_flags, describe, load_model, out_dir


def configure(parser: argparse.ArgumentParser) -> None:
    add_case_flags(parser, "")


def run(options: argparse.Namespace) -> int:
    model = load_model(options)
    report = model.report()
    files = design_files(model, report)
    out = out_dir(options, model)
    write_tree(files, out, design_names(model.case.name))
    describe(model)
    print(certificate_text(model, report))
    print(f"  wrote {out}: {', '.join(files)}")
    return 0


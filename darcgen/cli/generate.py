"""``darcgen [generate] --order N --rel-degree R ...``: derive a design and write its files."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..design import derive
from ..emit import BACKENDS, FUNCTIONS, check_name, cli_command, output_files, parse_langs, render
from ..emit.output import stale_files, write_tree
from ..shape import Shape
from .shape_flags import add_shape_flags, directory, shape_from, zero_from


def default_name(shape: Shape, float_build: bool) -> str:
    """``darc_<tag>`` (e.g. darc_n4r1k3), with ``_float`` for a float build."""
    return f"darc_{shape.tag}" + ("_float" if float_build else "")


def configure(parser: argparse.ArgumentParser) -> None:
    add_shape_flags(parser)
    out = parser.add_argument_group("output")
    langs = "; ".join(f"{b.lang}: {b.summary}" for b in BACKENDS.values())
    out.add_argument("--lang", default=",".join(BACKENDS), metavar="LANGS",
                     help=f"comma-separated languages ({langs}; default {','.join(BACKENDS)})")
    out.add_argument("--float", action="store_true",
                     help="C in float instead of double (F literals, no double promotion)")
    out.add_argument("--name", metavar="NAME",
                     help="C identifier: module name, C prefix and file stem "
                          "(default darc_<tag>, e.g. darc_n4r1k3; _float appended with --float)")
    out.add_argument("--out", type=directory, metavar="DIR",
                     help="output directory, replaced as a whole (default ./generated/NAME)")
    out.add_argument("--check", action="store_true",
                     help="write nothing; exit 1 and name each file in --out that differs "
                          "from a fresh render")


def run(options: argparse.Namespace) -> int:
    start = time.perf_counter()
    shape = shape_from(options)
    langs = parse_langs(options.lang)
    name = check_name(default_name(shape, options.float) if options.name is None
                      else options.name)  # fmt: skip
    out = Path(options.out) if options.out else Path("generated") / name
    zero = zero_from(options)
    design = derive(shape, zero=zero)
    command = cli_command(shape, name, langs, float_build=options.float, out=options.out,
                          zero=zero)
    files = render(design, name, langs, float_build=options.float, command=command)
    owned = output_files(name, list(BACKENDS))
    if options.check:
        problems = stale_files(files, out, owned)
        for line in problems:
            print(f"stale: {line}", file=sys.stderr)
        if not problems:
            print(f"up to date: {out} ({len(files)} files)")
        return 1 if problems else 0
    write_tree(files, out, owned)
    counts = ", ".join(f"{fn} {design.op_count(fn)}" for fn in FUNCTIONS)
    print(f"{name}: shape (n, rho, k, p, l) = {tuple(shape.as_dict().values())}, "
          f"backstepping steps N = {shape.nsteps}")  # fmt: skip
    print(f"  states NX = {shape.nx}, parameters NP = {shape.np}, NYR = {shape.nyr}, "
          f"NQ = {shape.nq}")  # fmt: skip
    print(f"  operations: {counts}")
    print(f"  wrote {out}: {', '.join(files)}")
    print(f"  in {time.perf_counter() - start:.2f} s (derivation {design.derive_seconds:.3f} s)")
    return 0


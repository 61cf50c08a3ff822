"""Emission: a Design as code. A core (:mod:`.core`) turns each contract function into a
straight-line program; backends print it (see README.md in this folder for adding one)."""

from __future__ import annotations

from collections.abc import Sequence

from ..design import Design
from ..exceptions import EmitError
from . import c99_backend, markdown_backend, numpy_backend
from .core import (
    FUNCTIONS,
    Backend,
    EmitContext,
    Program,
    build_program,
    build_programs,
    check_name,
    cli_command,
    preamble,
)

__all__ = [
    "BACKENDS",
    "FUNCTIONS",
    "Backend",
    "EmitContext",
    "EmitError",
    "Program",
    "build_program",
    "build_programs",
    "check_name",
    "cli_command",
    "output_files",
    "parse_langs",
    "render",
]

#: ``--lang`` name -> backend, in the order files are rendered.
BACKENDS: dict[str, Backend] = {
    b.lang: b for b in (numpy_backend.BACKEND, c99_backend.BACKEND, markdown_backend.BACKEND)
}


def parse_langs(langs: str | Sequence[str]) -> list[str]:
    """``"numpy,c"`` or ``["numpy", "c"]`` -> a list of known languages (duplicates dropped)."""
    items = langs.split(",") if isinstance(langs, str) else list(langs)
    out: list[str] = []
    for item in (x.strip() for x in items):
        if not item:
            continue
        if item not in BACKENDS:
            raise EmitError(f"unknown language {item!r}; choose from {', '.join(BACKENDS)}")
        if item not in out:
            out.append(item)
    if not out:
        raise EmitError(f"no language given; choose from {', '.join(BACKENDS)}")
    return out


def output_files(name: str, langs: Sequence[str]) -> list[str]:
    """File names that :func:`render` produces for these languages."""
    return [f for lang in parse_langs(langs) for f in BACKENDS[lang].files(name)]


def render(
    design: Design,
    name: str,
    langs: str | Sequence[str] = ("numpy", "c", "md"),
    *,
    float_build: bool = False,
    command: str | None = None,
) -> dict[str, str]:
    """Render a design as ``{filename: text}``; nothing touches the disk.

    Parameters
    ----------
    design : Design
        From :func:`darcgen.design.derive`.
    name : str
        A C identifier: the module name, the C prefix ``<name>_`` and the file stem.
    langs : str or sequence of str
        Any of "numpy", "c", "md" (comma-separated string or list).
    float_build : bool
        C only: ``float`` instead of ``double`` (float literals, no double promotion).
    command : str, optional
        The command line recorded in each header; default the equivalent ``darcgen`` command.

    Returns
    -------
    dict
        File name -> text, byte-identical for identical arguments.

    Raises
    ------
    EmitError
        Bad name or unknown language.
    """
    langs = parse_langs(langs)
    check_name(name)
    if command is None:
        command = cli_command(design.shape, name, langs, float_build=float_build,
                              zero=design.zero)
    ctx = EmitContext(
        design=design,
        name=name,
        programs=build_programs(design),
        preamble=preamble(design, name, command),
        float_build=float_build,
    )
    files: dict[str, str] = {}
    for lang in langs:
        files.update(BACKENDS[lang].render(ctx))
    return files

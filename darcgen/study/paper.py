"""The seed paper's published numbers that only the paper has, for the report to compare with.

``darcgen/study/paper.toml`` holds them as published: the track pitch, Table 2 (Hankel singular
values), Table 3 (reduced model), Table 4 (the paper's gains), Table 5 (results) and its claims.
The VCM itself (Table 1 plant, seek, runout) is the shipped case file ``darcgen/cases/vcm.toml``,
so no number is written twice.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from ..exceptions import CaseError

__all__ = ["PAPER_PATH", "paper_data"]

#: The paper's tables, shipped inside the package (next to this module).
PAPER_PATH: Path = Path(__file__).resolve().parent / "paper.toml"


def paper_data() -> dict[str, Any]:
    """Parsed ``darcgen/study/paper.toml`` (the seed paper's Tables 2-5 and claims).

    Read from the copy inside the package, so an installed darcgen needs no checkout. A fresh
    dict is returned on every call, so callers may modify it.

    Raises
    ------
    CaseError
        If the file is missing or not valid TOML.
    """
    try:
        with PAPER_PATH.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise CaseError(f"{PAPER_PATH}: the paper's data file is missing") from None
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{PAPER_PATH}: not valid TOML ({exc})") from None

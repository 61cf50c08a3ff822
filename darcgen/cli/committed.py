"""The designs committed under generated/, regenerated and checked from one list.

``python -m darcgen.cli.committed`` (``make generate``) rewrites them;
``python -m darcgen.cli.committed --check`` (``make check-generated``) exits 1 and names every
file that differs from a fresh render. Run both from the repository root: the recorded
regeneration commands use the relative path generated/<name>.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from .main import main as darcgen

#: name -> flags of ``darcgen`` (the VCM designs of the study, and the firmware example's float
#: build of vcm_k1).
COMMITTED: dict[str, list[str]] = {
    "vcm_k0": ["--order", "4", "--rel-degree", "1", "--dynamic-order", "0"],
    "vcm_k1": ["--order", "4", "--rel-degree", "1", "--dynamic-order", "1"],
    "vcm_k3": ["--order", "4", "--rel-degree", "1", "--dynamic-order", "3"],
    "vcm_k1_float": ["--order", "4", "--rel-degree", "1", "--dynamic-order", "1", "--float",
                     "--lang", "c"],
}  # fmt: skip

ROOT = "generated"


def command(name: str, check: bool = False) -> list[str]:
    """The ``darcgen`` arguments that (re)generate, or check, ``generated/<name>``."""
    return [*COMMITTED[name], "--name", name, "--out", f"{ROOT}/{name}",
            *(["--check"] if check else [])]  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    """Regenerate (or ``--check``) every committed design; the worst exit status of all."""
    parser = argparse.ArgumentParser(prog="python -m darcgen.cli.committed",
                                     description=__doc__.splitlines()[0])  # fmt: skip
    parser.add_argument("--check", action="store_true",
                        help="write nothing; fail naming each stale file")  # fmt: skip
    options = parser.parse_args(argv)
    return max(darcgen(command(name, options.check)) for name in COMMITTED)


if __name__ == "__main__":
    raise SystemExit(main())

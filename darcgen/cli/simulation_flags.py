"""The sampled loop's [simulation] keys as command-line flags of the case commands (design,
simulate, montecarlo, footprint): each replaces the case file's key and is checked by the case
file's own rules (darcgen.cases.load's overrides). Light, so footprint's shape-flag form does
not load the case workflow."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["SIMULATION_FLAGS", "add_simulation_flags", "simulation_overrides"]

#: The sampled loop's [simulation] keys a case command takes from the command line too
#: (docs/method.md section 13): flag, value type, help.
SIMULATION_FLAGS = {
    "mode": ("--mode", str, "sampled or continuous ([simulation].mode)"),
    "ts": ("--ts", float, "sampling period, file time unit (sampled mode: [simulation].ts)"),
    "compute_delay": ("--compute-delay", float,
                      "computation delay, file time unit ([simulation].compute_delay)"),
    "multirate": ("--multirate", int, "input updates per sample ([simulation].multirate)"),
    "step_method": ("--step-method", str, "the firmware step: rk4 or exact "
                                          "([simulation].step_method)"),
}  # fmt: skip


def add_simulation_flags(parser: argparse.ArgumentParser) -> None:
    """--mode, --ts, --compute-delay, --multirate, --step-method: each replaces the case's key,
    checked by the case file's own rules (darcgen.cases.load's overrides)."""
    group = parser.add_argument_group("sampled loop (replace the case's [simulation] keys)")
    for key, (flag, kind, text) in SIMULATION_FLAGS.items():
        group.add_argument(flag, dest=key, type=kind, metavar=key.upper(), help=text)


def simulation_overrides(options: argparse.Namespace) -> dict[str, Any]:
    """The [simulation] keys the command line gives (none for a command without the flags)."""
    return {key: value for key in SIMULATION_FLAGS
            if (value := getattr(options, key, None)) is not None}  # fmt: skip

"""``darcgen vcm``: the seed paper's VCM study (:mod:`darcgen.study.vcm`) and its table."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..cases.schema import MAX_INTEGER, MAX_SAMPLES
from ..study import vcm
from ..study.vcm import DEFAULT_SAMPLES, DEFAULT_SEED
from .common import bounded


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the flags of ``darcgen vcm`` to ``parser``."""
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("vcm-study"),
        metavar="DIR",
        help="output directory, replaced as a whole by the study's files (default ./vcm-study)",
    )
    parser.add_argument(
        "--samples",
        type=bounded(1, MAX_SAMPLES),
        default=DEFAULT_SAMPLES,
        metavar="N",
        help=f"Monte Carlo plants per family (default {DEFAULT_SAMPLES})",
    )
    parser.add_argument(
        "--workers",
        type=bounded(1),
        default=None,
        metavar="N",
        help="Monte Carlo processes (default: all cores; 1 = serial)",
    )
    parser.add_argument(
        "--seed",
        type=bounded(0, MAX_INTEGER),
        default=DEFAULT_SEED,
        help=f"seed of every random draw (default {DEFAULT_SEED})",
    )
    parser.add_argument(
        "--no-figures",
        action="store_true",
        help="write results.json only (no figures, no report.md)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run ``darcgen vcm`` with parsed ``args``; print the comparison table; return 0."""
    results = vcm.run(args.out, args.samples, args.workers, seed=args.seed,
                      figures=not args.no_figures, progress=not args.quiet)  # fmt: skip
    print(f"{'controller':<10} {'plant':<8} {'e_M um':>8} {'L2[e] um':>9} {'L2[u] V':>8}")
    for r in results["runs"]:
        print(f"{r['controller']:<10} {r['plant']:<8} {_values(r)}")
    for r in results["sampled_runs"]:
        if r["gains"] == "sampled-tuned" and r["plant"] == "full":
            inputs = f", {r['multirate']} inputs per sample" if r["multirate"] > 1 else ""
            print(f"sampled {r['controller']} ({r['shape']}), Ts {r['ts_s'] * 1e6:g} us{inputs}, "
                  f"delay {r['compute_delay_s'] * 1e6:g} us, "
                  f"{'float' if r['float'] else 'double'}: {_values(r)}")  # fmt: skip
    for title, mc in (("Monte Carlo", results["monte_carlo"]),
                      ("sampled Monte Carlo", results["monte_carlo_sampled"])):  # fmt: skip
        for name in ("typical", "p90", "worst"):
            m, any_stable = mc[name], mc["unstable"] < mc["samples"]
            print(f"{title} {mc['controller']} {name:<7} ({mc['samples']} plants, "
                  f"{mc['unstable']} unstable)"
                  + (f": e_M {m['e_M_um']:.3f} um, L2[e] {m['L2_e_um']:.3f} um, L2[u] "
                     f"{m['L2_u_V']:.2f} V" if any_stable else ""))  # fmt: skip
    for seek in results["monte_carlo_sampled"]["seeks"]:
        m, by = seek["worst"], seek["by_family"]
        print(f"sampled Monte Carlo seek {seek['seek']}, estimates kept from seek "
              f"{seek['seek'] - 1}: worst ({seek['unstable']} unstable)"
              + (f": e_M {m['e_M_um']:.3f} um ("
                 + ", ".join(f"{f} {_um(by[f]['worst']['e_M_um'])}" for f in by)
                 + f"), L2[e] {m['L2_e_um']:.3f} um"
                 if seek["unstable"] < seek["samples"] else ""))  # fmt: skip
    base = results["baseline"]
    worst, bmc = base["monte_carlo"]["worst"], base["monte_carlo"]
    print(f"classical baseline, sampled at {base['ts_s'] * 1e6:g} us, full: "
          + (f"e_M {base['e_M_um']:.3f} um, L2[e] {base['L2_e_um']:.3f} um, L2[u] "
             f"{base['L2_u_V']:.2f} V" if base["stable"] else base["verdict"])
          + f"; Monte Carlo worst ({bmc['samples']} plants, {bmc['unstable']} unstable)"
          + (f": e_M {worst['e_M_um']:.3f} um, L2[e] {worst['L2_e_um']:.3f} um"
             if bmc["unstable"] < bmc["samples"] else ""))  # fmt: skip
    print(f"wrote {Path(args.out) / 'results.json'} in {results['elapsed_s']:.1f} s")
    return 0


def _values(r: dict[str, Any]) -> str:
    """A run's e_M, L2[e], L2[u], or how it ended when it is not stable."""
    if r["stable"]:
        return f"{r['e_M_um']:8.3f} {r['L2_e_um']:9.3f} {r['L2_u_V']:8.2f}"
    if r["diverged_at_s"] is None:  # completed, but its envelope grows
        return str(r["message"])
    return f"diverged at {r['diverged_at_s'] * 1e3:.2f} ms"


def _um(value: float | None) -> str:
    """A length in um, or "-" where no run of the family was stable."""
    return "-" if value is None else f"{value:.3f}"

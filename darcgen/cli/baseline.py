"""``darcgen baseline CASE``: a classical PID-lead + notch + low-pass design for the case's
truth, tuned by the same optimizer on the same ``[tune]`` objective, reported beside the case's
D-ARC design (its ``[gains]``, e.g. a case written by ``darcgen tune``) on the same plants: the
honest answer to "is D-ARC worth it on my plant?". It writes a case file extending CASE with the
design as ``[baseline]``, which the VCM study reads."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..cases.baseline import (
    baseline,
    baseline_case_text,
    classical_run,
    comparison,
    resolutions,
    validate_classical,
    with_feedforward,
)
from ..cases.runs import warn_limits
from ..cases.tune import tuning_report, validate
from ..emit.output import write_tree
from . import common
from .simulation_flags import simulation_overrides
from .tune import (
    add_search_flags,
    excess_text,
    finish,
    format_row,
    measure_unit,
    output_names,
    prepare,
    report_files,
    row_of,
    summary_rows,
)


def run(options: argparse.Namespace) -> int:
    jobs = common.jobs(options)
    case = common.load_case(options)
    if options.no_feedforward:
        case = with_feedforward(case, False)
    name = case.name.removesuffix("_tuned")
    out = Path(options.out) if options.out else Path("generated") / f"{name}_baseline"
    state = out / f"{name}_baseline_state.pkl"
    written = f"{name}_baseline.toml"
    files = output_names(name, "baseline") + [written, state.name]
    prepare(out, state, files, options.resume)
    found = baseline(case, state, budget=options.budget, seed=options.seed,
                     resume=options.resume, jobs=jobs, scheduler=options.scheduler)  # fmt: skip
    model, spec = found.model, found.model.case.tune
    assert spec is not None
    nominal, rows = validate_classical(case, found.x, spec.validation, jobs,
                                       options.scheduler)  # fmt: skip
    classical = [row_of("classical, nominal", nominal), *summary_rows("classical", rows)]
    table, versus = classical, []
    darc = None
    if case.gains:  # the case's own D-ARC design, on the same plants
        ours_model = case.build()  # its [baseline] is the classical design's, not D-ARC's
        warn_limits(ours_model)  # why D-ARC may lose every plant the classical holds
        darc, darc_rows = validate(ours_model, spec.validation, jobs, options.scheduler)
        ours = [row_of("D-ARC, nominal", darc), *summary_rows("D-ARC", darc_rows)]
        table = [*ours, *classical]
        weights = list(tuning_report(model)["weights"])
        sources = {"darc": ours[0], "darc_worst": ours[2], "classical": classical[0],
                   "classical_worst": classical[2]}  # fmt: skip
        versus = [{**c, "unsettled": [k for k, row in sources.items()
                                      if c["measure"] == "settling" and row.get("unsettled")]}
                  for c in comparison(weights, ours[0], ours[2], classical[0], classical[2],
                                      resolutions(model, nominal, weights))]  # fmt: skip
    design: dict[str, Any] = found.family.describe(found.x, model.truth) | {
        "feedforward": model.case.baseline.feedforward}
    title = "classical PID-lead + notches + low-pass" + (
        " + reference feedforward" if model.case.baseline.feedforward else "")
    report = report_files(model, "baseline", title,
                          common.case_label(options), found.result, options.seed, table, rows,
                          classical_run(model, found.family, found.x),
                          extra={"classical": design, "comparison": versus},
                          comparison=versus)  # fmt: skip
    report[written] = baseline_case_text(options.case, out, f"{name}_baseline", found,
                                         simulation_overrides(options))  # fmt: skip
    report[state.name] = state.read_bytes()
    write_tree(report, out, files)
    common.describe(model)
    print(f"  classical: crossover {design['crossover']:.4g} rad/{model.units.internal_time}, "
          f"{len(design['notches'])} notches, feedforward "
          f"{'on' if design['feedforward'] else 'off'}; "
          f"best objective {found.result.best_value:.6g}")
    print(f"  classical, nominal: {format_row(model, nominal)}")
    if darc is not None:
        print(f"  D-ARC, nominal:     {format_row(model, darc)}")
        for c in versus:
            unit = measure_unit(model, c["measure"])
            print(f"  D-ARC against classical, {c['measure']}: "
                  f"{_percent(c, 'nominal', ('darc', 'classical'), unit)} nominal, "
                  f"{_percent(c, 'worst', ('darc_worst', 'classical_worst'), unit)} "
                  "Monte Carlo worst")
    print(f"  wrote {out}: {', '.join(sorted(report))}")
    return finish(nominal, out, "classical design")


def _percent(c: Mapping[str, Any], key: str, sides: tuple[str, str], unit: str) -> str:
    """D-ARC's excess ``c[key]`` as a percentage or a difference in ``unit`` (excess_text); "-"
    without one, and then which design did not settle, if one did not."""
    text = excess_text(c, key, unit)
    if text != "-":
        return text
    names = [name for name, side in zip(("D-ARC", "classical"), sides, strict=True)
             if side in c["unsettled"]]  # fmt: skip
    return f"- ({' and '.join(names)} not settled)" if names else "-"


def configure(parser: argparse.ArgumentParser) -> None:
    add_search_flags(parser, "./generated/<case name without _tuned>_baseline")
    parser.add_argument("--no-feedforward", action="store_true",
                        help="the feedback alone: no reference feedforward (the design model's "
                             "inverse); overrides [baseline].feedforward")

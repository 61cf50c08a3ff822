"""``darcgen montecarlo CASE``: the case's run on ``samples`` plants of its family, in parallel."""

from __future__ import annotations

import argparse
import json

from ..cases import load
from ..cases.runs import montecarlo
from ..emit.output import check_writable, write_tree
from ..exceptions import UsageError
from . import common


def run(options: argparse.Namespace) -> int:
    jobs = common.jobs(options)
    model = load(options.case).build()
    total = model.case.simulation.samples if options.samples is None else options.samples
    if total < 1 or total > 100_000:
        raise UsageError(f"--samples must be in 1..100000, got {total}")
    float_build = bool(options.float_build)
    name = model.case.name
    out, owned = common.out_dir(options, model, "_montecarlo"), [f"{name}_montecarlo.json"]
    check_writable(out, owned)  # before the runs, which may take long
    rows, summary = montecarlo(model, total, jobs, float_build, options.scheduler)
    record = {"case": model.case.file, "family": model.case.simulation.family,
              "samples": total, "seed": model.case.simulation.seed,
              "units": common.file_units(model), "summary": summary, "runs": rows}  # fmt: skip
    write_tree({owned[0]: json.dumps(record, indent=2) + "\n"}, out, owned)
    common.describe(model)
    counts = ", ".join(f"{n} {v}" for v, n in summary["verdicts"].items())
    print(f"  {summary['stable']}/{total} runs stable ({counts}); worst: "
          + common.format_metrics(model, summary["worst"]))  # fmt: skip
    if float_build:
        worst = summary["float"]["worst_relative_difference"]
        print("  float vs double, worst over the runs both builds finished: "
              + common.format_differences(worst, signed=False))  # fmt: skip
    print(f"  wrote {out}: {name}_montecarlo.json")
    return 0


def configure(parser: argparse.ArgumentParser) -> None:
    common.add_case_flags(parser, samples=True, float_check=True)

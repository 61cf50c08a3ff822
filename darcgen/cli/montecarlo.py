"""``darcgen montecarlo CASE``: the case's run on ``samples`` plants of its family, in parallel:
the rows and summary (JSON), the error envelope (NPZ and a plot) and the metrics' histograms.
Exit status 1 when a run is not stable (the files are written all the same), as simulate's."""

from __future__ import annotations

import argparse
import io
import json

import numpy as np

from ..cases.runs import METRICS, montecarlo
from ..emit.output import check_writable, write_tree
from ..exceptions import UsageError
from . import common, plots

#: Most seeks per plant: each is a whole run of the scenario.
MAX_SEEKS = 100


def run(options: argparse.Namespace) -> int:
    model = common.load_model(options)
    listed = model.case.family.size
    default = model.case.simulation.samples if listed is None else listed
    total = default if options.samples is None else options.samples
    limit = 100_000 if listed is None else listed
    if total < 1 or total > limit:
        why = "" if listed is None else f" (the family lists {listed} members)"
        raise UsageError(f"--samples must be in 1..{limit}{why}, got {total}")
    jobs = common.jobs(options)
    float_build = bool(options.float_build)
    name, u = model.case.name, model.units
    out = common.out_dir(options, model)
    owned = [f"{name}_montecarlo{s}" for s in
             (".json", "_histograms.png", "_envelope.npz", "_envelope.png")]  # fmt: skip
    check_writable(out, owned)  # before the runs, which may take long
    rows, summary, env = montecarlo(model, total, jobs, float_build, options.scheduler,
                                    box=options.box_ends, seeks=options.seeks)  # fmt: skip
    record = {"case": model.case.file, "family": model.case.family.kind,
              "samples": total, "seed": model.case.simulation.seed,
              "units": common.file_units(model), "summary": summary, "runs": rows}  # fmt: skip
    files: dict[str, str | bytes] = {f"{name}_montecarlo.json": json.dumps(record, indent=2) + "\n"}
    units = {"output": u.output, "input": u.input, "time": u.time, None: ""}
    values = {k: [r[k] for r in rows if r["stable"] and r[k] is not None] for k in METRICS}
    files[f"{name}_montecarlo_histograms.png"] = plots.histograms_png(
        values, {k: units[v] for k, v in METRICS.items()},
        f"{name}: {summary['stable']}/{total} stable runs")  # fmt: skip
    if env is not None:
        buf = io.BytesIO()
        np.savez(buf, t=env.time, e_min=env.lower, e_max=env.upper, e_median=env.median)
        files[f"{name}_montecarlo_envelope.npz"] = buf.getvalue()
        files[f"{name}_montecarlo_envelope.png"] = plots.envelope_png(env, name, u.time, u.output)
    write_tree(files, out, owned)
    common.describe(model)
    counts = ", ".join(f"{n} {v}" for v, n in summary["verdicts"].items())
    print(f"  {summary['stable']}/{total} runs stable ({counts}); worst: "
          + common.format_metrics(model, summary["worst"]))  # fmt: skip
    if summary["linearized_worst"] is not None:
        measure = "spectral radius - 1" if model.case.simulation.mode == "sampled" else "max Re"
        print(f"  linearized at rest, adaptation frozen: {summary['linearized_unstable']}/{total} "
              f"loops unstable (worst {measure} {summary['linearized_worst']:.3g})")
    if options.box_ends:
        where = ", ".join(f"{at}: {n}" for at, n in summary["linearized_box_at"].items())
        print(f"  with one adapted estimate at an end of its box: "
              f"{summary['linearized_box_unstable']}/{total} loops unstable"
              + (f" ({where})" if where else ""))  # fmt: skip
    if "identified" in summary:
        print(f"  identifier: a fit used on {summary['identified']}/{total} plants")
    for seek in summary.get("seeks", ()):
        print(f"  seek {seek['seek']}, estimates kept from seek {seek['seek'] - 1}: "
              f"{seek['stable']}/{total} runs stable"
              + ("; worst: " + common.format_metrics(model, seek["worst"]) if seek["stable"]
                 else ""))  # fmt: skip
    if summary["unsettled"]:
        count = summary["unsettled"]
        print(f"  {count} stable run{'s' if count > 1 else ''} did not settle (not in the "
              "worst settling_time)")  # fmt: skip
    if float_build:
        worst = summary["float"]
        print("  float vs double, worst over the runs both builds finished: "
              + common.format_differences(model, worst["worst_relative_difference"],
                                          worst["worst_absolute_difference"], signed=False))
    print(f"  wrote {out}: {', '.join(files)}")
    lost = total - min([summary["stable"]] + [s["stable"] for s in summary.get("seeks", ())])
    if lost:  # as simulate exits 1 on a run not stable, so a script can gate on the family
        what = "runs not stable" if options.seeks == 1 else "plants lost a seek"
        print(f"  {lost} of {total} {what}: exit status 1")
    return 1 if lost else 0


def configure(parser: argparse.ArgumentParser) -> None:
    common.add_case_flags(parser, "_montecarlo", samples=True, float_check=True)
    parser.add_argument("--box-ends", action="store_true",
                        help="also linearize each loop with each adapted estimate at each end "
                             "of its box, where adaptation may drift it (2 linearizations more "
                             "per adapted estimate and plant)")  # fmt: skip
    parser.add_argument("--seeks", type=common.bounded(1, MAX_SEEKS), default=1, metavar="N",
                        help="run the scenario N times on each plant, each from rest with the "
                             "estimates the seek before it ended with (default 1)")  # fmt: skip

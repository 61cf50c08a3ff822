"""``darcgen simulate CASE``: one closed-loop run on the truth plant: metrics and a plot."""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
from typing import Any

from ..cases import Model, load, runs
from ..emit.output import check_writable, write_tree
from ..simulation import SimulationResult
from . import common


def _plot_png(model: Model, res: SimulationResult) -> bytes:
    """y, y_r, e and u against time, in the file's units, as PNG bytes (nothing on disk)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    u, f = model.units, model.units.time_factor
    g, h = u.output_factor, u.input_factor
    shown = dataclasses.replace(res, time=res.time / f, y=res.y / g, yr=res.yr / g,
                                e=res.e / g, u=res.u / h,
                                diverged_at=None if res.diverged_at is None
                                else res.diverged_at / f)  # fmt: skip
    fig = Figure(figsize=(7, 6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    shown.plot(axes)
    for ax, label in zip(axes, (f"y [{u.output}]", f"e [{u.output}]", f"u [{u.input}]"),
                         strict=True):  # fmt: skip
        ax.set_ylabel(label)
    axes[-1].set_xlabel(f"t [{u.time}]")
    axes[0].set_title(f"{model.case.name}: {res.mode}, {res.message}")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def run(options: argparse.Namespace) -> int:
    model = load(options.case).build()
    name = model.case.name
    out = common.out_dir(options, model, "_simulation")
    owned = [f"{name}_simulation.json", f"{name}_simulation.png"]
    check_writable(out, owned)  # before the run
    res = runs.run(model)
    values = runs.metrics(model, res)
    record: dict[str, Any] = {"case": model.case.file, "mode": res.mode, "stable": bool(res.stable),
              "message": res.message, **runs.verdict(res), "units": common.file_units(model),
              "metrics": values}  # fmt: skip
    if options.float_build:
        record["float"] = runs.float_run(model, values)
    files: dict[str, str | bytes] = {owned[0]: json.dumps(record, indent=2) + "\n",
                                     owned[1]: _plot_png(model, res)}  # fmt: skip
    write_tree(files, out, owned)
    common.describe(model)
    print(f"  {res.mode} run on the truth plant: {res.message}")
    print(f"  verdict: {res.verdict} ({res.criterion})")
    print("  " + common.format_metrics(model, values))
    if options.float_build:
        single, diff = record["float"]["metrics"], record["float"]["relative_difference"]
        print("  float C build: " + common.format_metrics(model, single))
        print("  float vs double: " + common.format_differences(diff, signed=True))
    print(f"  wrote {out}: {', '.join(files)}")
    return 0 if res.stable else 1


def configure(parser: argparse.ArgumentParser) -> None:
    common.add_case_flags(parser, float_check=True)

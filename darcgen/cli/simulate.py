"""``darcgen simulate CASE``: one closed-loop run on the truth plant: metrics, a plot and the
time series (t, y, y_r, e, u in the file's units, NPZ)."""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
from typing import Any

import numpy as np

from ..cases import Model, runs
from ..emit.output import check_writable, write_tree
from ..simulation import SimulationResult
from . import common, plots


def in_file_units(model: Model, res: SimulationResult) -> SimulationResult:
    """The run's traces in the file's units (time, output, input)."""
    u, f = model.units, model.units.time_factor
    g, h = u.output_factor, u.input_factor
    return dataclasses.replace(res, time=res.time / f, y=res.y / g, yr=res.yr / g,
                               e=res.e / g, u=res.u / h,
                               diverged_at=None if res.diverged_at is None
                               else res.diverged_at / f)  # fmt: skip


def response_png(model: Model, shown: SimulationResult) -> bytes:
    """y, y_r, e and u of ``shown`` (a run in the file's units: :func:`in_file_units`) against
    time, as PNG bytes (nothing on disk)."""
    u = model.units

    def draw(fig: Any) -> None:
        axes = fig.subplots(3, 1, sharex=True)
        shown.plot(axes)
        for ax, label in zip(axes, (f"y [{u.output}]", f"e [{u.output}]", f"u [{u.input}]"),
                             strict=True):  # fmt: skip
            ax.set_ylabel(label)
        axes[-1].set_xlabel(f"t [{u.time}]")
        axes[0].set_title(f"{model.case.name}: {shown.mode}, {shown.message}")

    return plots.png(7, 6, draw)


def _timeseries_npz(shown: SimulationResult) -> bytes:
    """t, y, y_r, e, u (file units) as an NPZ archive: exact float64, loadable by numpy.load."""
    buf = io.BytesIO()
    np.savez(buf, t=shown.time, y=shown.y, y_r=shown.yr, e=shown.e, u=shown.u)
    return buf.getvalue()


def _no_settling_time(model: Model) -> str:
    """Why a stable run's settling_time is "-": it left the band after the move, or the case
    gives it no window (the move ends after a disturbance switches on, or after the horizon)."""
    u, f = model.units, model.units.time_factor
    end = model.reference().settled_at / f
    if runs.settling_window(model):
        return (f"settling_time -: |e| did not stay within the settling band after the move's "
                f"end at {end:.4g} {u.time} ([metrics].settle_band)")
    stop = runs.settling_stop(model) / f
    return (f"settling_time -: not measured, the move ends at {end:.4g} {u.time}, after the "
            f"[disturbance] switches on or the run ends ({stop:.4g} {u.time})")


def run(options: argparse.Namespace) -> int:
    model = common.load_model(options)
    name = model.case.name
    out = common.out_dir(options, model)
    owned = [f"{name}_simulation.json", f"{name}_simulation.png", f"{name}_simulation.npz"]
    check_writable(out, owned)  # before the run
    res = runs.run(model)
    values = runs.metrics(model, res)
    record: dict[str, Any] = {"case": model.case.file, "mode": res.mode, "stable": bool(res.stable),
              "message": res.message, **runs.verdict(res), "units": common.file_units(model),
              "metrics": values}  # fmt: skip
    if model.case.identifier is not None:  # what the output-error identifier did
        record["identifier_fits"] = res.fits
    if options.float_build:
        record["float"] = runs.float_run(model, values)
    shown = in_file_units(model, res)
    files: dict[str, str | bytes] = {owned[0]: json.dumps(record, indent=2) + "\n",
                                     owned[1]: response_png(model, shown),
                                     owned[2]: _timeseries_npz(shown)}  # fmt: skip
    write_tree(files, out, owned)
    common.describe(model)
    print(f"  {res.mode} run on the truth plant: {res.message}")
    print(f"  verdict: {res.verdict} (criterion: {res.criterion})")  # the rule, not a finding
    if model.case.identifier is not None:
        print(f"  identifier: {res.fits} fits used (method.md §23: a fit is used when it "
              "explains the samples to [identifier].accept times the noise and lies in the "
              "widened box)")  # fmt: skip
    print("  " + common.format_metrics(model, values))
    if res.stable and values["settling_time"] is None:
        print("  " + _no_settling_time(model))
    if options.float_build:
        compared = record["float"]
        print("  float C build: " + common.format_metrics(model, compared["metrics"]))
        print("  float vs double: " + common.format_differences(
            model, compared["relative_difference"], runs.below_resolution(compared),
            signed=True))  # fmt: skip
    print(f"  wrote {out}: {', '.join(files)}")
    return 0 if res.stable else 1


def configure(parser: argparse.ArgumentParser) -> None:
    common.add_case_flags(parser, "_simulation", float_check=True)

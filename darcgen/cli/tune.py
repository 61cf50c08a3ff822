"""``darcgen tune CASE``: D-ARC gains for a case file, a case file with them, and a report.

The search's state is kept in the output directory after every generation, so ``--resume``
continues a stopped run (to the result the uninterrupted run would have reached); the tuned
case extends CASE with the gains, and the report validates it on the Monte Carlo's plants,
which the tuning never saw.
"""

from __future__ import annotations

import argparse
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..analysis.montecarlo import summarize
from ..analysis.tune import MAX_BUDGET, MAX_SEED, REJECTED, WEIGHTS, SearchResult
from ..cases import Model, parse, runs
from ..cases.tune import tune, tuned_case_text, tuning_report, validate
from ..emit.core import render_template
from ..emit.output import foreign_files, write_tree
from ..exceptions import OutputError, UsageError
from ..simulation import SimulationResult
from . import common
from .shape_flags import directory
from .simulate import in_file_units, response_png
from .simulation_flags import add_simulation_flags, simulation_overrides

#: Columns of the validation table: what the objective can weight, then u_max.
COLUMNS = (*WEIGHTS, "u_max")


def run(options: argparse.Namespace) -> int:
    jobs = common.jobs(options)
    case = common.load_case(options)
    name = case.name
    out = Path(options.out) if options.out else Path("generated") / f"{name}_tune"
    state = out / f"{name}_tune_state.pkl"
    files = output_names(name, "tune") + [state.name, f"{name}_tuned.toml"]
    prepare(out, state, files, options.resume)
    tuned = tune(case, state, budget=options.budget, seed=options.seed,
                 resume=options.resume, jobs=jobs, scheduler=options.scheduler)  # fmt: skip
    case_file = out / f"{name}_tuned.toml"
    text = tuned_case_text(options.case, out, f"{name}_tuned", tuned.gains,
                           simulation=simulation_overrides(options))  # fmt: skip
    # validated as parsed, written with the report: a stop in the validation left the tuned
    # case in --out without its report
    validated = parse(text, case_file.name, stem=case_file.stem, directory=out).build()
    spec = validated.case.tune
    assert spec is not None
    nominal, rows = validate(validated, spec.validation, jobs, options.scheduler)
    table = [row_of("D-ARC, nominal", nominal), *summary_rows("D-ARC", rows)]
    report = report_files(validated, "tune", "D-ARC gains from darcgen tune",
                          common.case_label(options),
                          tuned.result, options.seed, table, rows, runs.run(validated),
                          gains=text.split("[gains]\n", 1)[1].strip())  # fmt: skip
    report[state.name] = state.read_bytes()
    report[case_file.name] = text
    write_tree(report, out, files)
    common.describe(validated)
    print(f"  {tuned.result.evaluations} candidates, best objective "
          f"{tuned.result.best_value:.6g}; nominal: {format_row(validated, nominal)}")
    print(f"  wrote {out}: {', '.join(sorted(report))}")
    return finish(nominal, out, "gains")


def finish(nominal: Mapping[str, Any], out: Path, what: str) -> int:
    """Exit status 0, or 1 with a line saying what to do when the design found does not hold
    the nominal loop (the files are written all the same: the search can be resumed)."""
    if nominal["stable"]:
        return 0
    print(f"  the {what} found do not hold the nominal loop (no stable candidate yet): "
          f"continue the search with --resume --out {out} and a larger --budget, or widen "
          "[tune]'s bounds (docs/gains.md)")
    return 1


def prepare(out: Path, state: Path, owned: Sequence[str], resume: bool) -> None:
    """Check ``out`` for a search's state: refuse foreign files and a resume without state.
    The search makes ``out`` with its first state, so a case it refuses leaves nothing."""
    if resume and not state.is_file():
        raise UsageError(f"--resume: no search state {state} (run without --resume first)")
    if out.exists():
        if not out.is_dir():
            raise OutputError(f"{out} is a file; choose a directory")
        foreign = sorted(p.name for p in out.iterdir() if p.name not in owned)
        if foreign:
            raise foreign_files(out, foreign)


def output_names(name: str, kind: str) -> list[str]:
    """The report's files."""
    return [f"{name}_{kind}.md", f"{name}_{kind}.json", f"{name}_trace.png",
            f"{name}_response.png"]  # fmt: skip


def row_of(label: str, values: Mapping[str, Any]) -> dict[str, Any]:
    row = {"plant": label, "stable": values.get("stable", True),
           **{k: values.get(k) for k in COLUMNS}}  # fmt: skip
    return _unsettled(row, [values["settling"]] if values.get("settled") is False else [],
                      counted=False)  # fmt: skip


def summary_rows(label: str, rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Median and worst of the validation runs (over the stable ones; the count says how many)."""
    stats = summarize(rows, COLUMNS)
    stable = f"{stats.stable}/{stats.samples}"
    scores = [r["settling"] for r in rows if r["stable"] and r.get("settled") is False]
    return [_unsettled({"plant": f"{label}, Monte Carlo median", "stable": stable,
                        **stats.median}, scores, counted=True),
            _unsettled({"plant": f"{label}, Monte Carlo worst", "stable": stable,
                        **stats.worst}, scores, counted=True)]  # fmt: skip


def _unsettled(row: dict[str, Any], scores: Sequence[float], counted: bool) -> dict[str, Any]:
    """``row`` with a settling value that is the objective's score of a run that did not settle
    (``scores``: the window, longer than any settling time) as None, and ``unsettled``: how many
    runs did not (``counted``, a Monte Carlo row) or True; it printed as a time past the horizon
    (0.5005 s of a 0.5 s run)."""
    value = row.get("settling")
    if scores and value is not None and value >= min(scores):
        return {**row, "settling": None, "unsettled": len(scores) if counted else True}
    return row


def cell(row: Mapping[str, Any], key: str) -> str:
    """One value of a table row: a number, ``-`` (none: the run was not stable), or "not
    settled" (with how many runs for a Monte Carlo row)."""
    count = row.get("unsettled") if key == "settling" else None
    if count is True:
        return "not settled"
    if count:
        return f"not settled ({count} run{'s' if count > 1 else ''})"
    return _number(row.get(key))


def format_row(model: Model, values: Mapping[str, Any]) -> str:
    unit = {"settling": model.units.time, "overshoot": "", "e_M": model.units.output,
            "L2_e": model.units.output, "L2_u": model.units.input, "u_max": model.units.input}
    row = row_of("", values)

    def one(key: str) -> str:
        text = cell(row, key)
        return text if text == "not settled" else f"{text} {unit[key]}".rstrip()

    return ", ".join(f"{k} = {one(k)}" for k in COLUMNS)


def excess_text(c: Mapping[str, Any], key: str, unit: str) -> str:
    """D-ARC's excess ``c[key]`` over the classical design (darcgen.cases.baseline.comparison)
    as a percentage, or as the difference in the measure's file ``unit`` where the classical
    value is too small to take a fraction of; ``-`` for neither (a run without the value)."""
    if c[key] is not None:
        return f"{100.0 * c[key]:+.1f} %"
    difference = c.get(f"{key}_difference")
    return "-" if difference is None else f"{difference:+.3g} {unit.strip('1')}".rstrip()


def _number(v: Any) -> str:
    return "-" if v is None else f"{v:.4g}"


def report_files(model: Model, kind: str, title: str, case: str, result: SearchResult,
                 seed: int, table: Sequence[Mapping[str, Any]], rows: Sequence[Mapping[str, Any]],
                 response: SimulationResult, gains: str = "",
                 extra: Mapping[str, Any] | None = None,
                 comparison: Sequence[Mapping[str, Any]] = (),
                 ) -> dict[str, str | bytes]:  # fmt: skip
    """The report (markdown, JSON, the objective trace and the nominal run ``response`` as
    PNG); ``comparison``: D-ARC against the classical design per objective measure
    (:func:`darcgen.cases.baseline.comparison`)."""
    name, u = model.case.name.removesuffix("_tuned"), model.units
    objective = tuning_report(model)
    sim = model.case.simulation
    columns = ["plant", "stable", *(f"{k} [{measure_unit(model, k)}]" for k in COLUMNS)]
    cells = [[str(r["plant"]), str(r["stable"]), *(cell(r, k) for k in COLUMNS)]
             for r in table]  # fmt: skip
    text = render_template(
        "report/tune.md.jinja", name=name, title=title, case=case, mode=sim.mode,
        ts=sim.ts if sim.mode == "sampled" else None, units=common.file_units(model),
        objective=objective,
        band=_number(objective["band"] or 0.01 * abs(model.case.reference.height)),
        samples=len(rows), evaluations=result.evaluations, rejected=result.rejected,
        seed=seed, best=result.best_value, columns=columns, table=cells, gains=gains,
        comparison=[{**c, "unit": measure_unit(model, c["measure"]),
                     **{k: "not settled" if k in c.get("unsettled", ()) else _number(c[k])
                        for k in ("darc", "classical", "darc_worst", "classical_worst")},
                     **{k: excess_text(c, k, measure_unit(model, c["measure"]))
                        for k in ("nominal", "worst")}} for c in comparison],
        stable=[r["stable"] for r in table if str(r["plant"]).endswith("worst")],
        internal=u.internal_text(),
        resolution=f"{runs.RESOLUTION:.0e}",
    )  # fmt: skip
    record = {"case": case, "units": common.file_units(model), "objective": objective,
              "search": {"seed": seed, "evaluations": result.evaluations,
                         "best": _finite(result.best_value),
                         "trace": [[n, _finite(v)] for n, v in result.trace]},
              "validation": {"table": list(table), "runs": list(rows)},
              **(extra or {})}  # fmt: skip
    return {f"{name}_{kind}.md": text, f"{name}_{kind}.json": json.dumps(record, indent=2) + "\n",
            f"{name}_trace.png": _trace_png(result, title),
            f"{name}_response.png": response_png(model,
                                                 in_file_units(model, response))}  # fmt: skip


def measure_unit(model: Model, key: str) -> str:
    """The file unit of objective measure ``key`` ("1" for the overshoot, a fraction)."""
    u = model.units
    return {"settling": u.time, "overshoot": "1", "L2_u": u.input, "u_max": u.input}.get(key,
                                                                                     u.output)


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) and v < REJECTED / 2 else None


def _trace_png(result: SearchResult, title: str) -> bytes:
    """The best objective after each generation (the feasible part, log scale)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3.5))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    points = [(n, v) for n, v in result.trace if _finite(v) is not None]
    if points:
        ax.semilogy(*zip(*points, strict=True), marker=".")
    ax.set_xlabel("candidates evaluated")
    ax.set_ylabel("best objective")
    ax.set_title(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def configure(parser: argparse.ArgumentParser) -> None:
    add_search_flags(parser, "./generated/<case name>_tune")


def add_search_flags(parser: argparse.ArgumentParser, default_out: str) -> None:
    """CASE, --out (its ``default_out`` named in --help), --seed, --budget, --resume, --jobs,
    --scheduler and the sampled loop's [simulation] flags (tune and baseline: the case file
    they write has those keys)."""
    parser.add_argument("case", metavar="CASE", help="case file (TOML) with a [tune] table")
    parser.add_argument("--out", type=directory, metavar="DIR",
                        help=f"output directory (holds the search state; default {default_out})")
    parser.add_argument("--seed", type=common.bounded(0, MAX_SEED), default=0,
                        help="the optimizer's seed (default 0)")
    parser.add_argument("--budget", type=common.bounded(1, MAX_BUDGET), metavar="N",
                        help="candidate evaluations (default [tune].budget)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the search whose state is in the output directory")
    common.add_executor_flags(parser)
    add_simulation_flags(parser)

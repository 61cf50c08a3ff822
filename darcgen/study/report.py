"""Figures and ``report.md`` of a study (the last stage of the pipeline).

Plain data in, file contents out: the study hands over its results dictionary (the content of
``results.json``), the two plant models and a few traces in report units (s, um, V); nothing
here simulates, designs or touches the disk. Figures are PNG bytes drawn with matplotlib's Agg
backend (headless); the study writes them with ``report.md`` and ``results.json`` in one
transaction (:func:`darcgen.emit.output.write_tree`), so an interrupted run leaves the previous
set or the new one, never a mix.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..emit.core import render_template

if TYPE_CHECKING:
    import control

__all__ = ["FIGURES", "Trace", "figure_file", "figures", "markdown"]

Array = NDArray[np.float64]

#: The figures, in the order they are drawn (file :func:`figure_file` of each).
FIGURES = ("bode", "tracking", "error", "adaptation", "compare")

#: Frequency grid of the Bode plot (Hz): the paper's Fig. 2 spans the VCM's resonances.
BODE_HZ = np.logspace(1, 4.5, 800)


@dataclass(frozen=True)
class Trace:
    """One run's signals in report units (time in s, position in um, input in V).

    ``theta_ratio`` holds theta_hat_j(t) / theta_j of the design model, one row per entry.
    """

    time_s: Array
    y_um: Array
    yr_um: Array
    u_V: Array
    e_um: Array
    w_um: Array
    theta_ratio: Array
    t_on_s: float


# -- figures ------------------------------------------------------------------------------------


def _response(sys: control.StateSpace, time_unit_s: float) -> tuple[Array, Array]:
    """Magnitude (dB) and unwrapped phase (deg) on :data:`BODE_HZ` of a model in scaled time."""
    s = 2j * np.pi * BODE_HZ * time_unit_s
    a, b, c, d = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    eye = np.eye(a.shape[0])
    g = np.array([(c @ np.linalg.solve(si * eye - a, b))[0, 0] + d[0, 0] for si in s])
    return 20 * np.log10(np.abs(g)), np.degrees(np.unwrap(np.angle(g)))


def figure_file(key: str) -> str:
    """The PNG file name of figure ``key`` (one of :data:`FIGURES`)."""
    return f"fig_{key}.png"


def figures(
    full: control.StateSpace,
    reduced: control.StateSpace,
    traces: dict[str, Trace],
    theta_names: Sequence[str],
    *,
    main: str = "D-ARC k=1",
    time_unit_s: float = 1e-3,
) -> tuple[dict[str, str], dict[str, bytes]]:
    """Draw the paper's Figs. 2-5 and a comparison of all controllers.

    Parameters
    ----------
    full, reduced : control.StateSpace
        12th-order and design models, with time in units of ``time_unit_s``.
    traces : dict
        Controller name -> its run on the 12th-order model.
    theta_names : sequence of str
        Labels of the theta entries (legend of the adaptation figure).
    main : str
        The controller of Figs. 3-5.
    time_unit_s : float
        Time unit of the models, in seconds.

    Returns
    -------
    names : dict
        Figure key -> file name (for results.json and report.md).
    files : dict
        File name -> PNG bytes.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names: dict[str, str] = {}
    files: dict[str, bytes] = {}

    def save(fig: Any, key: str) -> None:
        fig.tight_layout()
        names[key] = figure_file(key)
        buf = io.BytesIO()
        fig.savefig(buf, dpi=110, format="png")
        files[names[key]] = buf.getvalue()
        plt.close(fig)

    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    for sys, style, label in ((full, "-", "12th-order model"), (reduced, "--", "reduced (4th)")):
        mag, phase = _response(sys, time_unit_s)
        ax_m.semilogx(BODE_HZ, mag, style, label=label)
        ax_p.semilogx(BODE_HZ, phase, style)
    ax_m.set_ylabel("|G| (dB re 1 um/V)")
    ax_m.legend()
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (Hz)")
    ax_m.set_title("Fig. 2: VCM frequency response, full and reduced model")
    save(fig, "bode")

    tr = traces[main]
    ms = tr.time_s * 1e3
    fig, (ax_u, ax_y) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    ax_u.plot(ms, tr.u_V)
    ax_u.set_ylabel("u (V)")
    ax_u.set_title(f"Fig. 3: {main} on the 12th-order model")
    ax_y.plot(ms, tr.y_um, label="y (measured)")
    ax_y.plot(ms, tr.yr_um, "--", label="y_r")
    ax_y.set_ylabel("position (um)")
    ax_y.set_xlabel("t (ms)")
    ax_y.legend()
    save(fig, "tracking")

    fig, (ax_e, ax_w) = plt.subplots(2, 1, figsize=(7, 5.5))
    ax_e.plot(ms, tr.e_um)
    ax_e.set_ylabel("e = y - y_r (um)")
    ax_e.set_xlabel("t (ms)")
    ax_e.set_title(f"Fig. 4: {main}, tracking error and runout")
    late = tr.time_s >= tr.t_on_s - 1e-3
    ax_w.plot(ms[late], tr.e_um[late], label="e")
    ax_w.plot(ms[late], tr.w_um[late], ":", label="runout w")
    ax_w.set_ylabel("um")
    ax_w.set_xlabel("t (ms)")
    ax_w.legend()
    save(fig, "error")

    fig, ax = plt.subplots(figsize=(7, 4))
    for row, label in zip(tr.theta_ratio, theta_names, strict=True):
        ax.plot(ms, row, label=label)
    ax.set_ylabel("theta_hat / theta (design model)")
    ax.set_xlabel("t (ms)")
    ax.set_title(f"Fig. 5: {main}, parameter adaptation")
    ax.legend(ncol=4, fontsize="small")
    save(fig, "adaptation")

    fig, ax = plt.subplots(figsize=(7, 4))
    for label, trace in traces.items():
        ax.plot(trace.time_s * 1e3, trace.e_um, label=label)
    ax.set_ylabel("e (um)")
    ax.set_xlabel("t (ms)")
    ax.set_title("Tracking error on the 12th-order model, every controller")
    ax.legend()
    save(fig, "compare")
    return names, files


# -- report.md ----------------------------------------------------------------------------------


def _num(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    return (
        f"{value:.{digits}g}" if abs(value) >= 1e4 or abs(value) < 1e-3 else f"{value:.{digits}f}"
    )


def _sig(value: float) -> str:
    """A gain with 4 significant digits (they are data, so print them as stored)."""
    return f"{value:.4g}"


def _gains_rows(gains: dict[str, dict[str, Any]], fields: Sequence[str]) -> list[list[str]]:
    def cell(value: Any) -> str:
        if isinstance(value, list | tuple):
            return ", ".join(_sig(v) for v in value)
        return _sig(value)

    return [[n, *(cell(g[f]) for f in fields)] for n, g in gains.items()]


def _cell(value: Any) -> str:
    """A table cell: text as it is, numbers through :func:`_num`."""
    return value if isinstance(value, str) else _num(value)


def _run_rows(runs: Sequence[dict[str, Any]], extra: Sequence[str] = ()) -> list[list[Any]]:
    rows = []
    for r in runs:
        status = ("stable" if r["stable"] else r["verdict"] if r["diverged_at_s"] is None
                  else f"diverged at {_num(r['diverged_at_s'] * 1e3)} ms")  # fmt: skip
        settle = r["settling_time_s"]
        rows.append(
            [
                r["controller"],
                *(r[key] for key in extra),
                r["plant"],
                status,
                r["e_M_um"],
                r["L2_e_um"],
                r["L2_u_V"],
                r["e_F_um"],
                r["chattering"],
                "-" if settle is None else _num(settle * 1e3),
                r["runout_attenuation"],
            ]
        )
    return rows


def _sampled_rows(runs: Sequence[dict[str, Any]]) -> list[list[Any]]:
    """The sampled-data rows: the run columns, then the intersample maximum and, for a float
    build, its difference from the double one."""
    rows = []
    for row, r in zip(_run_rows(runs, ["gains"]), runs, strict=True):
        pct = r.get("float_vs_double_pct") or {}
        diff = ("-" if not pct or None in pct.values()
                else " / ".join(f"{pct[key]:+.2f}" for key in _MC_KEYS))  # fmt: skip
        rows.append([*row[:3], _num(r["ts_s"] * 1e6), r["multirate"],
                     _num(r["compute_delay_s"] * 1e6), "float C" if r["float"] else "double",
                     r["step_method"], *row[3:7],
                     r["intersample_e_max"], diff])  # fmt: skip
    return rows


_SAMPLED_HEADER = ("controller", "gains", "plant", "Ts (us)", "inputs per sample",
                   "delay (us)", "build", "step",
                   "outcome", "e_M (um)", "L2[e] (um)", "L2[u] (V)", "max |e| between samples (um)",
                   "float vs double (%: e_M / L2[e] / L2[u])")  # fmt: skip


def _target(name: str, value: float | None, target: float) -> list[Any]:
    """One row of the sampled-vs-Table-5 comparison, with the verdict in words."""
    if value is None:
        return [name, target, "-", "not met: the run is not stable"]
    if value <= target:
        return [name, target, value, f"met ({_num(target - value)} um below)"]
    return [name, target, value,
            f"not met: {_num(value - target)} um above ({value / target:.2f} x the target)"]


def _tuned_rows(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The sampled-tuned design's rows on the 12th-order model in the sampled Monte Carlo's
    build (float C or double)."""
    mc = results["monte_carlo_sampled"]
    return [r for r in results["sampled_runs"] if r["gains"] == "sampled-tuned"
            and r["plant"] == "full" and r["float"] == mc["float"]]  # fmt: skip


def _sampled_nominal(results: dict[str, Any]) -> dict[str, Any]:
    """The sampled-tuned first-order D-ARC on the 12th-order model at the sampled Monte Carlo's
    Ts, input rate and build, no computation delay: the row the targets and the baseline are
    held to."""
    mc = results["monte_carlo_sampled"]
    return next(r for r in _tuned_rows(results)
                if math.isclose(r["ts_s"], mc["ts_s"]) and r["multirate"] == mc["multirate"]
                and r["compute_delay_s"] == 0.0)  # fmt: skip


def _sampled_targets(results: dict[str, Any]) -> list[list[Any]]:
    """The issue's acceptance targets (the paper's Table 5, Set 1 and worst case, and no plant
    lost) against the sampled first-order D-ARC at the case file's Ts with ZOH and no
    computation delay (float C when the study ran it) and its sampled Monte Carlo."""
    paper, mc = results["paper_results"], results["monte_carlo_sampled"]
    nominal = _sampled_nominal(results)
    worst = mc["worst"]
    return [
        _target("e_M, 12th-order model", nominal["e_M_um"], paper["set1"]["e_M_um"]),
        _target("L2[e], 12th-order model", nominal["L2_e_um"], paper["set1"]["L2_e_um"]),
        _target(f"worst e_M, Monte Carlo ({mc['unstable']} of {mc['samples']} unstable)",
                worst["e_M_um"], paper["worst"]["e_M_um"]),
        _target(f"worst L2[e], Monte Carlo ({mc['unstable']} of {mc['samples']} unstable)",
                worst["L2_e_um"], paper["worst"]["L2_e_um"]),
        ["unstable plants (a count), Monte Carlo", 0, mc["unstable"],
         "met" if mc["unstable"] == 0 else f"not met: {mc['unstable']} of {mc['samples']} "
                                           "plants lost"],
        ["unstable linearized loops (a count), Monte Carlo", 0, mc["linearized_unstable"],
         "met" if mc["linearized_unstable"] == 0 else
         f"not met: {mc['linearized_unstable']} of {mc['samples']} loops grow, at rest with "
         "adaptation frozen (too slowly for some to show in 20 ms)"],
    ]  # fmt: skip


#: How a verdict row of :func:`_against` begins when the D-ARC meets it.
_MET = ("D-ARC no worse", "D-ARC better")


def _against(name: str, darc: float | None, base: float | None,
             lost: tuple[int, int] = (0, 0)) -> list[Any]:  # fmt: skip
    """One row of the D-ARC-vs-baseline verdict: lower is better. ``lost``: the plants each
    loses in a Monte Carlo, whose worst case is then unbounded (the maxima cover the stable
    runs only)."""
    if lost[0] < lost[1]:
        return [name, darc, base, "-", f"{_MET[1]}: the baseline is unstable on {lost[1]} "
                                       f"plants, the D-ARC on {lost[0]} (the maxima are over "
                                       "the stable runs)"]  # fmt: skip
    if darc is None or base is None:
        return [name, darc, base, "-", "no verdict: a run is not stable"]
    ratio = f"{darc / base:.3g}" if base else "-"
    verdict = (_MET[0] if darc <= base else f"D-ARC falls short by {_num(darc - base)}"
               + (f" ({darc / base:.2f} x)" if base else ""))  # fmt: skip
    return [name, darc, base, ratio, verdict]


def _baseline_section(results: dict[str, Any]) -> dict[str, Any]:
    """The classical baseline beside the sampled first-order D-ARC (same Ts, scenario and
    Monte Carlo plants): its design, both runs, both Monte Carlo summaries, the verdict of
    issue 13 (no worse nominally, better in the Monte Carlo worst case), and ``short``: whether
    a row of it falls short, which the report then explains."""
    base, mc = results["baseline"], results["monte_carlo_sampled"]
    darc = _sampled_nominal(results)
    darc_name = f"{mc['controller']}, sampled-tuned"
    worst, base_worst = mc["worst"], base["monte_carlo"]["worst"]
    lost = (mc["unstable"], base["monte_carlo"]["unstable"])
    keys = (*_MC_KEYS, "intersample_e_max")
    verdict = [
        _against("e_M (um), 12th-order model", darc["e_M_um"], base.get("e_M_um")),
        _against("L2[e] (um), 12th-order model", darc["L2_e_um"], base.get("L2_e_um")),
        _against("worst e_M (um), Monte Carlo", worst["e_M_um"], base_worst["e_M_um"],
                 lost),
        _against("worst L2[e] (um), Monte Carlo", worst["L2_e_um"], base_worst["L2_e_um"],
                 lost),
        _against("unstable plants, Monte Carlo", mc["unstable"],
                 base["monte_carlo"]["unstable"]),
    ]  # fmt: skip
    return {
        "base": base,
        "header": ("controller", "Ts (us)", "e_M (um)", "L2[e] (um)", "L2[u] (V)",
                   "max |e| between samples (um)"),
        "rows": [[name, _num(r["ts_s"] * 1e6), *(r.get(key) for key in keys)]
                 for name, r in ((darc_name, darc), (base["controller"], base))],
        "mc_rows": _mc_rows({darc_name: mc, base["controller"]: base["monte_carlo"]}),
        "verdict_header": ("measure", "sampled D-ARC", "baseline", "ratio", "verdict"),
        "verdict": verdict,
        "short": any(not row[4].startswith(_MET) for row in verdict),
    }  # fmt: skip


def _run_header(extra: Sequence[str] = ()) -> tuple[str, ...]:
    return ("controller", *extra, "plant", "outcome", "e_M (um)", "L2[e] (um)", "L2[u] (V)",
            "e_F (um)", "c_u", "settling (ms)", "runout att.")  # fmt: skip


def _mc_rows(controllers: dict[str, Any]) -> list[list[Any]]:
    """Monte Carlo summaries per controller, both families together and each apart."""
    rows = []
    for name, entry in controllers.items():
        for family, summary in (("both", entry), *entry["by_family"].items()):
            typical, worst = summary["typical"], summary["worst"]
            rows.append([name, family, summary["unstable"], *(typical[key] for key in _MC_KEYS),
                         summary["p90"]["e_M_um"], *(worst[key] for key in _MC_KEYS)])  # fmt: skip
    return rows


def _sampled_seeks(mc: dict[str, Any]) -> dict[str, Any]:
    """The sampled Monte Carlo's summaries by name: the scenario's seek, then each later one."""
    name = f"{mc['controller']}, sampled-tuned"
    return {name: mc} | {f"{name}, seek {s['seek']}": s for s in mc.get("seeks", ())}


_MC_HEADER = ("controller", "family", "unstable", "typ. e_M", "typ. L2[e]", "typ. L2[u]",
              "p90 e_M", "worst e_M", "worst L2[e]", "worst L2[u]")  # fmt: skip
_MC_KEYS = ("e_M_um", "L2_e_um", "L2_u_V")


def _roots_text(roots: Sequence[Sequence[float]]) -> str:
    out = []
    for re, im in roots:
        if im < 0:
            continue
        out.append(f"{re:.2f} +- {im:.2f}j" if im > 0 else f"{re:.2f}")
    return ", ".join(out)


def markdown(results: dict[str, Any], procedure: str = "") -> str:
    """The text of report.md for a results dictionary (see :func:`darcgen.study.vcm.run`),
    laid out by ``templates/report/report.md.jinja``."""
    paper, mc = results["paper_results"], results["monte_carlo"]
    headline = next(r for r in results["runs"] if r["k"] == 1 and r["plant"] == "full")
    metrics = ("e_M_um", "L2_e_um", "L2_u_V")
    certificates = results["certificates"]
    alternatives = results["alternative_runs"]
    return render_template(
        "report/report.md.jinja",
        results=results,
        paper=paper,
        mc=mc,
        red=results["reduced"],
        procedure=procedure,
        cell=_cell,
        num=_num,
        roots=_roots_text,
        headline=[
            ["paper, Set 1", *(paper["set1"][k] for k in metrics)],
            ["darcgen, 12th-order model", *(headline[k] for k in metrics)],
            ["paper, worst case", *(paper["worst"][k] for k in metrics)],
            [f"darcgen, Monte Carlo worst ({mc['samples']} plants, {mc['unstable']} unstable)",
             *(mc["worst"][k] for k in metrics)],
            ["darcgen, Monte Carlo median", *(mc["typical"][k] for k in metrics)],
        ],  # fmt: skip
        hsv_header=("mode", *(str(i + 1) for i in range(len(results["hankel_singular_values"])))),
        hsv_rows=[["darcgen", *results["hankel_singular_values"]],
                  ["paper", *results["paper_hankel_singular_values"]]],  # fmt: skip
        run_header=_run_header(),
        runs=_run_rows(results["runs"]),
        sampled_header=_SAMPLED_HEADER,
        sampled_runs=_sampled_rows(results["sampled_runs"]),
        target_header=("target (issue 13: paper, Table 5)", "target (um)", "sampled D-ARC (um)",
                       "verdict"),  # fmt: skip
        sampled_targets=_sampled_targets(results),
        mc_sampled=results["monte_carlo_sampled"],
        baseline=_baseline_section(results),
        mc_sampled_rows=_mc_rows(_sampled_seeks(results["monte_carlo_sampled"])),
        variants=_run_rows(results["variants"]),
        mc_header=_MC_HEADER,
        mc_rows=_mc_rows(mc["controllers"]),
        mc_alternative_rows=_mc_rows(mc["alternatives"]),
        alternative_header=(*_run_header(), "certificates met"),
        alternative_runs=[[*row, ", ".join(r["certificates"])]
                          for row, r in zip(_run_rows(alternatives), alternatives, strict=True)],
        gains_header_1=("controller", *_GAINS_1),
        gains_rows_1=_gains_rows(results["gains"], _GAINS_1),
        gains_header_2=("controller", *_GAINS_2),
        gains_rows_2=_gains_rows(results["gains"], _GAINS_2),
        cert_header=("controller", *next(iter(certificates.values()))),
        cert_rows=[[name, *("certified" if c["certified"] else "not certified"
                            for c in cert.values())] for name, cert in certificates.items()],
    )  # fmt: skip


#: The gain columns of the report's two gain tables.
_GAINS_1 = ("observer_poles", "f", "r", "w_scale", "gamma")
_GAINS_2 = ("g", "kappa", "d", "delta")


"""Reproduce the gain search of the VCM study ("Gain selection" in darcgen.study.vcm).

    python examples/vcm_gains_search.py K [--mode sampled] [--lemma1] [--float-tol TOL]
                                          [--start CASE.toml]

Runs stages 1-3 for dynamic order K (stage 3 only with --start, from the [gains] of that case
file, whose [design].k must be K) and prints the result as the [gains] table of a case file
(the study's sets are the case files darcgen.study.gains.GAIN_CASES names). With --lemma1,
stage 3 keeps the Lemma-1 condition met (g_i = 1.001 (N/4) sum_j 1/kappa_j). With --float-tol, a
set whose float C build moves e_M, L2[e] or L2[u] by more than TOL (relative) on the nominal
plant or either of the next two tuning plants scores inf: firmware runs the float build. A few
minutes per K on one core; the numbers in the shipped file came from runs of this search (stage 3
was repeated from its own result until it stopped improving).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from darcgen.analysis.families import perturb_full, scale_modes
from darcgen.design import derive
from darcgen.pipeline import build_controller
from darcgen.study.gains import Gains, case_gains
from darcgen.study.paper import paper_data
from darcgen.study.vcm import Study, simulate_case

TUNE_SEED = 99  # not the Monte Carlo's seed: the validation plants stay unseen
_SET1 = paper_data()["paper_results"]["set1"]
TARGET = (_SET1["e_M_um"], _SET1["L2_e_um"])  # the paper's Set 1: e_M, L2[e] (um)


def tuning_set(study: Study) -> list[tuple[str, object]]:
    rng = np.random.default_rng(TUNE_SEED)
    plants = [("full", study.full)]
    plants += [("full", perturb_full(study.full, 0.12, rng)) for _ in range(24)]
    plants += [("reduced", study.plant("reduced", i, TUNE_SEED)) for i in range(6)]
    for first in (0.9, 1.1):
        for zeta in (0.9, 1.0):
            upper = scale_modes(
                study.full, [first, 1, 1, 0.9, 0.9, 0.9], [1, 1, 1, zeta, zeta, zeta]
            )
            plants.append(("full", upper))
    return plants


def objective(study: Study, k: int, gains: Gains, plants: list, mode: str,
              float_tol: float | None = None) -> float:  # fmt: skip
    """Worst ratio to the paper's Set 1 over the tuning set, for the gains as they are written
    (5 significant digits); inf when a run diverges or the float check fails."""
    gains, worst = rounded(gains), 0.0
    for label, plant in plants:
        m = simulate_case(study, k, plant, label=label, gains=gains, mode=mode).metrics
        if m is None:
            return math.inf
        worst = max(worst, m.e_M_um / TARGET[0], m.L2_e_um / TARGET[1])
    checked = [plant for _, plant in plants[:3]]  # the nominal plant and two perturbed ones
    if float_tol is not None and not float_agrees(study, k, gains, checked, mode, float_tol):
        return math.inf
    return worst


def float_agrees(study: Study, k: int, gains: Gains, plants: list, mode: str,
                 tol: float) -> bool:  # fmt: skip
    """The float C build's e_M, L2[e], L2[u] within ``tol`` of double's on every plant.

    Each plant is another draw of the rounding noise, so a loop that agrees on all of them by
    luck alone is unlikely.
    """
    single_ctl = build_controller(study.shape(k), f"vcm_k{k}", float_build=True)
    for plant in plants:
        runs = [simulate_case(study, k, plant, gains=gains, mode=mode, controller=ctl).metrics
                for ctl in (None, single_ctl)]  # fmt: skip
        if any(m is None for m in runs):
            return False
        double, single = (np.array([m.e_M_um, m.L2_e_um, m.L2_u_V]) for m in runs)
        if not np.all(np.abs(single / double - 1.0) <= tol):
            return False
    return True


def rounded(gains: Gains) -> Gains:
    """The gains as :func:`toml_table` writes them (the search scores what it ships)."""
    return Gains(**{key: tuple(float(f"{v:.5g}") for v in value) if isinstance(value, tuple)
                    else value for key, value in gains.as_dict().items()})  # fmt: skip


def make(p: float, s: float, f, r, w_scale: float, gamma, n_steps: int) -> Gains:
    zero = (0.0,) * n_steps
    return Gains(tuple(-p * (1 + s * np.arange(4))), tuple(gamma), w_scale, 0.0, tuple(f), zero,
                 zero, zero, tuple(r))  # fmt: skip


def regressor_scale(study: Study, k: int, gains: Gains) -> np.ndarray:
    """max_t |phi_ij| over the steps i, on the design model without adaptation."""
    shape = study.shape(k)
    design = derive(shape)
    probe = design.lambdify({
        f"phi{i}": design.named[f"phi_{i}"].entries for i in range(1, shape.nsteps + 1)
    })
    case = simulate_case(study, k, study.design.sys, gains=gains, record_x=True)
    res = case.result
    phis = probe(res.x, res.y, study.scenario.reference(shape.nyr)(res.time), [], case.P)
    return np.max(
        [[np.max(np.abs(np.broadcast_to(v, res.y.shape))) for v in phi] for phi in phis.values()],
        axis=0,
    )


def search(study: Study, k: int, mode: str, lemma1: bool, start: Gains | None,
           n1: int, n3: int, float_tol: float | None = None) -> tuple[float, Gains]:  # fmt: skip
    rng = np.random.default_rng(k)
    n_steps, plants = k + 1, tuning_set(study)
    score = lambda g: objective(study, k, g, plants, mode, float_tol)  # noqa: E731
    if start is None:
        draws = []
        for _ in range(n1):  # stage 1: no adaptation
            g = make(
                rng.uniform(1.5, 6.0),
                rng.uniform(0.0, 0.5),
                np.exp(rng.uniform(math.log(0.01), math.log(10), n_steps)),
                np.exp(rng.uniform(math.log(1e3), math.log(1e12), n_steps)),
                float(rng.choice([0.0, 1.0])) if k >= 2 else 1.0,
                np.zeros(8),
                n_steps,
            )
            draws.append((score(g), g))
        draws.sort(key=lambda d: d[0])
        best = (math.inf, draws[0][1])
        for value, g in draws[:4]:  # stage 2: normalised adaptation
            if math.isfinite(value):
                scale = regressor_scale(study, k, g)
                for g0 in (0.03, 0.1, 0.3, 1.0, 3.0):
                    trial = g.with_(gamma=tuple(g0 / scale**2))
                    best = min(best, (score(trial), trial), key=lambda d: d[0])
        value, gains = best
    else:
        value, gains = score(start), start
    for _ in range(n3):  # stage 3: local multiplicative steps
        poles = np.asarray(gains.observer_poles)
        p = float(np.clip(-poles[0] * math.exp(0.09 * rng.normal()), 1.0, 15.0))
        s = float(np.clip(poles[1] / poles[0] - 1 + 0.03 * rng.normal(), 0.0, 0.8))
        trial = gains.with_(
            observer_poles=tuple(-p * (1 + s * np.arange(4))),
            f=tuple(np.asarray(gains.f) * np.exp(0.3 * rng.normal(size=n_steps))),
            r=tuple(np.asarray(gains.r) * np.exp(0.6 * rng.normal(size=n_steps))),
            gamma=tuple(np.asarray(gains.gamma) * math.exp(0.3 * rng.normal())),
        )
        if lemma1:
            kappa = np.asarray(gains.kappa[1:]) * np.exp(0.3 * rng.normal(size=k))
            g_i = 1.001 * n_steps / 4 * float(np.sum(1.0 / kappa))
            trial = trial.with_(kappa=(0.0, *kappa), g=(g_i,) * n_steps)
        trial_value = score(trial)
        if trial_value < value:
            value, gains = trial_value, trial
    return value, gains


def toml_table(name: str, gains: Gains) -> str:
    lines = [f"[{name}]"]
    for key, value in gains.as_dict().items():
        if isinstance(value, tuple):
            value = "[" + ", ".join(f"{float(v):.5g}" for v in value) + "]"
        lines.append(f"{key} = {value}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("k", type=int)
    parser.add_argument("--mode", choices=("continuous", "sampled"), default="continuous")
    parser.add_argument("--lemma1", action="store_true")
    parser.add_argument("--float-tol", type=float, help="reject sets the float build moves more")
    parser.add_argument("--start", help="a case file whose [gains] (for K) to refine")
    parser.add_argument("--stage1", type=int, default=400)
    parser.add_argument("--stage3", type=int, default=600)
    args = parser.parse_args(argv)
    study = Study.default()
    start = None
    if args.start:
        k, start = case_gains(args.start)
        if k != args.k:
            parser.error(f"{args.start} is a design of order k = {k}, not {args.k}")
    value, gains = search(study, args.k, args.mode, args.lemma1, start, args.stage1, args.stage3,
                          args.float_tol)  # fmt: skip
    print(f"# worst tuning-set objective {value:.4f}")
    print(toml_table("gains", rounded(gains)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""The checks of method.md §4 on a numeric parameter vector P, reported, never assumed.

None of them blocks generation: a design with uncertified gains may still work in simulation,
and the user should see exactly which guarantee they gave up. Hard errors (a NaN, an empty box,
a b_m interval through zero) are different: :func:`validate` raises for those, because the
generated law divides by b_hat_m and b_low.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from .exceptions import ParameterError
from .shape import Shape


@dataclass(frozen=True)
class Check:
    name: str
    certified: bool
    detail: str
    values: dict[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class Report:
    checks: list[Check]

    @property
    def all_certified(self) -> bool:
        return all(c.certified for c in self.checks)

    def __getitem__(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def as_dict(self) -> dict[str, dict[str, object]]:
        return {c.name: asdict(c) for c in self.checks}

    def __str__(self) -> str:
        width = max(len(c.name) for c in self.checks)
        lines = []
        for c in self.checks:
            verdict = "certified    " if c.certified else "NOT certified"
            lines.append(f"{c.name:<{width}}  {verdict}  {c.detail}")
        return "\n".join(lines)


def vector(value: ArrayLike, name: str) -> np.ndarray:
    """``value`` as a flat float array (a copy), or a ParameterError naming it: NumPy's own
    ValueError for "abc" or a ragged list is no darcgen error."""
    try:
        return np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be numbers (an array or a list), got "
                             f"{type(value).__name__}: {exc}") from None


def split(shape: Shape, P: ArrayLike) -> dict[str, np.ndarray]:
    """The named parts of P (contract.md order)."""
    P = np.asarray(P, dtype=float) if isinstance(P, np.ndarray) else vector(P, "P")
    if P.shape != (shape.np,):
        raise ParameterError(f"parameter vector has shape {P.shape}; expected ({shape.np},)")
    return {name: P[sl] for name, sl in shape.param_slices.items()}


#: Gains a controller may be generated with fixed at 0 (``derive(..., zero=...)``, method.md
#: §3.6): nonnegative damping and robust gains whose terms then drop out of the law.
ZERO_GAINS = ("w", "delta", "g", "kappa", "d")


def check_zero(names: Iterable[str]) -> tuple[str, ...]:
    """``names`` (one name or several) in :data:`ZERO_GAINS` order, each once; anything else
    is refused."""
    given = {names} if isinstance(names, str) else set(names)
    bad = sorted(given - set(ZERO_GAINS))
    if bad:
        raise ParameterError(f"cannot fix {', '.join(bad)} at zero: only the gains "
                             f"{', '.join(ZERO_GAINS)} can be (their terms drop out of the law)")
    return tuple(name for name in ZERO_GAINS if name in given)


def validate(shape: Shape, P: np.ndarray, zero: Iterable[str] = ()) -> None:
    """Raise ParameterError for values the generated law cannot run with (``zero``: the gains
    the controller was generated with fixed at 0, which must then be 0 in P)."""
    parts = split(shape, P)
    for name, value in parts.items():
        if not np.all(np.isfinite(value)):
            raise ParameterError(f"parameter {name} has a non-finite entry: {value.tolist()}")
    lo, hi = parts["theta_min"], parts["theta_max"]
    names = shape.theta_names()
    for j in range(shape.ntheta):
        if not lo[j] < hi[j]:
            raise ParameterError(
                f"parameter box is empty for theta[{j}] ({names[j]}): "
                f"theta_min = {lo[j]:g} must be < theta_max = {hi[j]:g}"
            )
    ib = shape.ib
    if lo[ib] <= 0.0 <= hi[ib]:
        raise ParameterError(
            f"the b_m interval [{lo[ib]:g}, {hi[ib]:g}] contains 0; its sign must be known"
        )
    for name in ("f", "r"):
        if np.any(parts[name] <= 0):
            raise ParameterError(f"gains {name} must be > 0, got {parts[name].tolist()}")
    for name in ("gamma", "w", "delta", "g", "kappa", "d"):
        if np.any(parts[name] < 0):
            raise ParameterError(f"gains {name} must be >= 0, got {parts[name].tolist()}")
    for name in check_zero(zero):
        if np.any(parts[name] != 0):
            raise ParameterError(f"gains {name} must be 0: the controller was generated with "
                                 f"{name} fixed at zero, got {parts[name].tolist()}")


def b_low(shape: Shape, P: np.ndarray) -> float:
    """The end of b_m's interval nearest zero."""
    parts = split(shape, P)
    lo, hi = parts["theta_min"][shape.ib], parts["theta_max"][shape.ib]
    return float(lo if lo > 0 else hi)


def kharitonov(lower: np.ndarray, upper: np.ndarray) -> list[np.ndarray]:
    """The four Kharitonov polynomials of an interval polynomial.

    ``lower``/``upper`` hold coefficients from the highest power down (numpy.poly order). The
    interval polynomial is Hurwitz for every coefficient choice iff these four are (the leading
    interval must exclude 0).
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if lower[0] < 0:  # a negative leading coefficient: flip the sign of the whole family
        lower, upper = -upper, -lower
    lo, hi = lower[::-1], upper[::-1]  # ascending powers c_0, c_1, ...
    patterns = ("llhh", "hhll", "lhhl", "hllh")
    polys = []
    for pattern in patterns:
        coeffs = [lo[i] if pattern[i % 4] == "l" else hi[i] for i in range(len(lo))]
        polys.append(np.array(coeffs[::-1]))
    return polys


def max_real_part(poly: np.ndarray) -> float:
    """Largest real part of the roots (-inf for a nonzero constant)."""
    poly = np.trim_zeros(np.asarray(poly, float), "f")
    if len(poly) <= 1:
        return -math.inf
    return float(np.max(np.roots(poly).real))


def certify(shape: Shape, P: ArrayLike) -> Report:
    """Evaluate every certificate of method.md §4 for the numeric parameters P (array_like, as
    simulate takes it)."""
    P = vector(P, "P")
    validate(shape, P)
    parts = split(shape, P)
    return Report([
        _robust(shape, parts),
        _lemma1(shape, parts),
        _minimum_phase(shape, parts),
        _sign_b_m(shape, parts),
        _a0_hurwitz(parts),
    ])


def _robust(shape: Shape, parts: dict[str, np.ndarray]) -> Check:
    need = math.sqrt(shape.ntheta) * (parts["theta_max"] - parts["theta_min"])
    have = parts["w"]
    short = [j for j in range(shape.ntheta) if have[j] < need[j]]
    detail = (
        "W_j >= sqrt(n_theta) (theta_max_j - theta_min_j) for all j"
        if not short
        else f"W_j too small for j = {short}: need [{', '.join(f'{need[j]:.4g}' for j in short)}]"
        f", have [{', '.join(f'{have[j]:.4g}' for j in short)}]"
    )
    return Check("robust condition", not short, detail,
                 {"w": have.tolist(), "required": need.tolist()})


def _lemma1(shape: Shape, parts: dict[str, np.ndarray]) -> Check:
    big_n = shape.nsteps
    kappa = parts["kappa"][1:]
    if np.any(kappa <= 0):
        need = math.inf if big_n > 1 else 0.0
    else:
        need = big_n / 4 * float(np.sum(1.0 / kappa))
    g = parts["g"]
    ok = bool(np.all(g >= need))
    detail = f"g_i >= (N/4) sum_(j>=2) 1/kappa_j = {need:.4g}; min g_i = {float(np.min(g)):.4g}"
    return Check("Lemma-1 condition", ok, detail, {"g": g.tolist(), "required": need})


def _minimum_phase(shape: Shape, parts: dict[str, np.ndarray]) -> Check:
    b = slice(shape.n, shape.n + shape.m + 1)
    lower, upper = parts["theta_min"][b], parts["theta_max"][b]
    margins = [max_real_part(p) for p in kharitonov(lower, upper)]
    worst = max(margins)
    ok = worst < 0
    detail = (f"B(s) Hurwitz over the whole box (Kharitonov); max Re(zero) = {worst:.4g}"
              if shape.m > 0 else "B(s) = b_0 has no zeros")
    return Check("minimum phase over box", ok, detail, {"kharitonov_max_real": margins})


def _sign_b_m(shape: Shape, parts: dict[str, np.ndarray]) -> Check:
    lo, hi = parts["theta_min"][shape.ib], parts["theta_max"][shape.ib]
    sign = "+" if lo > 0 else "-"
    return Check("sign of b_m fixed", True, f"b_m in [{lo:g}, {hi:g}], sign {sign}",
                 {"b_low": float(lo if lo > 0 else hi)})


def _a0_hurwitz(parts: dict[str, np.ndarray]) -> Check:
    poly = np.concatenate([[1.0], parts["k_obs"]])
    worst = max_real_part(poly)
    return Check("A0 Hurwitz", worst < 0,
                 f"observer poles max Re = {worst:.4g}", {"max_real": worst})

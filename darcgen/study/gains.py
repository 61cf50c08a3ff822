"""Design constants of the VCM controllers, kept as case files, and their parameter vectors P.

The paper's Table 4 does not carry over: it is written for its non-smooth robust terms, in
seconds, and violates its own Lemma 1 (method.md section 4). darcgen's gains, in ms/um/V, were
chosen by the procedure in :mod:`darcgen.study.vcm` (module docstring, repeated in
``report.md``) and are the ``[gains]`` tables of the shipped case files (:data:`GAIN_CASES`:
``vcm.toml`` and the files that extend it), so a gain set is written once and is a case the case
workflow runs as it is. :func:`gain_sets` reads them on first use (also as
:data:`DEFAULT_GAINS` and :data:`ALTERNATIVE_GAINS`). The sampled-tuned first-order D-ARC has
a design model, shape and units of its own, so the study runs its case as a whole
(:func:`darcgen.study.vcm.sampled_case`), not as a gain set of this design.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..analysis.families import theta_box
from ..cases import CASES_DIR, load, parameters
from ..exceptions import ParameterError
from ..shape import Shape

__all__ = [
    "GAIN_CASES",
    "Gains",
    "case_gains",
    "gain_sets",
]

#: The case files (in darcgen/cases/) of each gain set, one per dynamic order k ([design].k).
GAIN_CASES: dict[str, tuple[str, ...]] = {
    "continuous": ("vcm_k0.toml", "vcm.toml", "vcm_k2.toml", "vcm_k3.toml"),
    "alternative": ("vcm_alternative_k1.toml", "vcm_alternative_k2.toml",
                    "vcm_alternative_k3.toml"),
}  # fmt: skip

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Gains:
    """The runtime constants of one design (method.md section 3), in ms/um/V.

    Attributes
    ----------
    observer_poles : tuple of float
        Roots of det(sI - A0) (rad/ms); k_obs are the coefficients of their polynomial.
    gamma : tuple of float
        Diagonal of Gamma, in theta's order (method.md section 1).
    w_scale : float
        Robust weights as a multiple of the certified ones,
        ``W_j = w_scale sqrt(n_theta) (theta_max_j - theta_min_j)``; 1 meets the robust
        condition exactly, 0 switches the robust terms off.
    delta : float
        Bound of the lumped disturbance in the y' channel (um/ms).
    f, g, kappa, d, r : tuple of float
        Per-step constants, N = rho + k of each (kappa_1 is unused by the law).
    """

    observer_poles: tuple[float, ...]
    gamma: tuple[float, ...]
    w_scale: float
    delta: float
    f: tuple[float, ...]
    g: tuple[float, ...]
    kappa: tuple[float, ...]
    d: tuple[float, ...]
    r: tuple[float, ...]

    def parameters(self, shape: Shape, theta: ArrayLike, box: float) -> Array:
        """The flat parameter vector P (contract.md layout) for the box ``theta -+ box |theta|``
        (:func:`darcgen.cases.parameters`, as for a case file).

        Raises
        ------
        ParameterError
            A per-step tuple whose length is not N, or a theta/gamma/pole count that does not
            fit the shape.
        """
        lo, hi = theta_box(theta, box)
        return parameters(shape, lo, hi, asdict(self),
                          lambda key, rule: ParameterError(f"gains {key}: {rule} (shape "
                                                           f"{shape.tag})"))  # fmt: skip

    def as_dict(self) -> dict[str, object]:
        return asdict(self)

    def with_(self, **changes: object) -> Gains:
        """A copy with some fields replaced (for studies of one constant)."""
        return replace(self, **changes)  # type: ignore[arg-type]


def case_gains(path: str | Path) -> tuple[int, Gains]:
    """The dynamic order k and the ``[gains]`` of a case file, as the study's :class:`Gains`.

    Raises
    ------
    CaseError
        The case file breaks a rule, or its ``[gains]`` are not in the study's form: real
        ``observer_poles`` (not ``k_obs``) and ``w_scale`` (not ``w``).
    """
    case = load(path)
    written = dict(case.gains)
    for key, other in (("observer_poles", "k_obs"), ("w_scale", "w")):
        if key not in written:
            raise case.error(f"[gains].{other}", f"the VCM study's gain sets give {key} "
                                                 f"instead of {other}")  # fmt: skip
    poles = written.pop("observer_poles")
    assert isinstance(poles, tuple)
    if any(p.imag for p in poles):
        raise case.error("[gains].observer_poles", "the VCM study's observer poles are real")
    return case.k, Gains(observer_poles=tuple(float(p.real) for p in poles),
                         **written)  # type: ignore[arg-type]  # fmt: skip


@functools.cache
def gain_sets() -> dict[str, dict[int, Gains]]:
    """The shipped gain sets (read once, on first use): ``"continuous"``, the chosen constants
    per dynamic order k (0 = conventional ARC) in continuous time; ``"alternative"``, the
    other side of the Lemma-1 trade-off (continuous time: k = 1 searched without the condition,
    k = 2 and k = 3 with it)."""
    return {name: dict(case_gains(CASES_DIR / file) for file in files)
            for name, files in GAIN_CASES.items()}  # fmt: skip


#: Module attributes that name one gain set each, read on first access (PEP 562), so importing
#: this module reads no file: DEFAULT_GAINS (continuous time, the comparison), ALTERNATIVE_GAINS
#: (the other side of the Lemma-1 trade-off).
_NAMED_SETS = {"DEFAULT_GAINS": "continuous", "ALTERNATIVE_GAINS": "alternative"}


def __getattr__(name: str) -> dict[int, Gains]:
    if name in _NAMED_SETS:
        return gain_sets()[_NAMED_SETS[name]]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""Design constants of the VCM controllers, kept as data, and their parameter vectors P.

The paper's Table 4 does not carry over: it is written for its non-smooth robust terms, in
seconds, and violates its own Lemma 1 (method.md section 4). darcgen's gains, in ms/um/V, were
chosen by the procedure in :mod:`darcgen.study.vcm` (module docstring, repeated in
``report.md``) and live in ``darcgen/data/vcm_gains.toml``: one table per gain set and dynamic
order k, read on first use by :func:`gain_sets` (also as :data:`DEFAULT_GAINS`,
:data:`SAMPLED_GAINS` and :data:`ALTERNATIVE_GAINS`).
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..analysis.families import theta_box
from ..cases import parameters
from ..exceptions import CaseError, ParameterError
from ..shape import Shape

__all__ = [
    "GAINS_PATH",
    "Gains",
    "gain_sets",
    "load_gains",
]

#: The study's gain sets, shipped inside the package.
GAINS_PATH: Path = Path(__file__).resolve().parent.parent / "data" / "vcm_gains.toml"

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


def load_gains(path: str | Path = GAINS_PATH) -> dict[str, dict[int, Gains]]:
    """Read gain sets from TOML: ``[<set>.k<k>]`` tables with the fields of :class:`Gains`.

    Raises
    ------
    CaseError
        Missing or invalid file, a table name that is not ``k<integer>``, or fields that are
        missing, unknown or of the wrong kind.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise CaseError(f"{path}: cannot read gain sets ({exc})") from None
    names = {f.name for f in fields(Gains)}
    out: dict[str, dict[int, Gains]] = {}
    for set_name, tables in data.items():
        out[set_name] = {}
        for key, table in tables.items():
            where = f"{path}: [{set_name}.{key}]"
            if not (key.startswith("k") and key[1:].isdigit()):
                raise CaseError(f"{where}: gain tables are named k<dynamic order>, e.g. k1")
            if set(table) != names:
                raise CaseError(f"{where}: needs exactly the fields {sorted(names)}, "
                                f"got {sorted(table)}")  # fmt: skip
            try:
                values = {n: float(v) if n in ("w_scale", "delta") else tuple(map(float, v))
                          for n, v in table.items()}  # fmt: skip
            except (TypeError, ValueError) as exc:
                raise CaseError(f"{where}: {exc}") from None
            out[set_name][int(key[1:])] = Gains(**values)
    return out


@functools.cache
def gain_sets() -> dict[str, dict[int, Gains]]:
    """The shipped gain sets (read once, on first use): ``"continuous"``, the chosen constants
    per dynamic order k (0 = conventional ARC) in continuous time; ``"sampled"``, first-order
    D-ARC tuned by the same procedure for the sampled-data loop (Ts = 25 us, ZOH, the emitted
    ``_step``; the continuous-time sets lose stability when sampled); ``"alternative"``, the
    other side of the Lemma-1 trade-off (continuous time: k = 1 searched without the condition,
    k = 2 and k = 3 with it)."""
    return load_gains()


#: Module attributes that name one gain set each, read on first access (PEP 562), so importing
#: this module reads no file: DEFAULT_GAINS (continuous time, the comparison), SAMPLED_GAINS
#: (first-order D-ARC tuned for the 25 us sampled-data loop), ALTERNATIVE_GAINS (the other side
#: of the Lemma-1 trade-off).
_NAMED_SETS = {"DEFAULT_GAINS": "continuous", "SAMPLED_GAINS": "sampled",
               "ALTERNATIVE_GAINS": "alternative"}  # fmt: skip


def __getattr__(name: str) -> dict[int, Gains]:
    if name in _NAMED_SETS:
        return gain_sets()[_NAMED_SETS[name]]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

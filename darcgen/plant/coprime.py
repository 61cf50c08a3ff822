"""Whether a transfer function's numerator and denominator share a root: a non-minimal model.

A design model whose B(s) and A(s) share a root is not minimal, and its coefficients theta =
(-a, b) are not identifiable: a combination (p, q) of the K-filters' regressor entries is the
input filtered by p(s) A(s) - q(s) B(s), a linear map of (p, q) whose matrix is the Sylvester
matrix of A and B; it is singular, and the entries dependent whatever the input, exactly when A
and B share a root (near singular when they nearly do). The test here is local to each root, a
root of one polynomial put into the other (its relative backward error), so it depends neither
on how widely the roots are spread nor on how a multiple root scatters when computed from
coefficients: the pair is found from the side that computes it accurately.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["COMMON_ROOT_RTOL", "CommonRoot", "backward_error", "nearest_common_root"]

#: A root of one polynomial counts as the other's too when changing the other's coefficients
#: by at most this relative amount makes it one: coefficients written to six significant
#: digits cannot tell such a pair apart.
COMMON_ROOT_RTOL = 1e-6


@dataclass(frozen=True)
class CommonRoot:
    """The root of one polynomial nearest to being the other's, and how near (``error``: the
    least relative change of the other's coefficients that makes it a root there)."""

    root: complex
    error: float

    @property
    def shared(self) -> bool:
        """Whether the two polynomials share the root, to :data:`COMMON_ROOT_RTOL`."""
        return self.error <= COMMON_ROOT_RTOL


def backward_error(poly: ArrayLike, x: complex) -> float:
    """The least relative change of ``poly``'s coefficients that makes ``x`` a root of it.

    Parameters
    ----------
    poly : array_like of float
        Coefficients, highest power first.
    x : complex
        The candidate root.

    Returns
    -------
    float
        ``|p(x)| / sum_i |p_i| |x|^(deg - i)`` (0 when ``p(x)`` is 0), in 0..1.

    Examples
    --------
    >>> backward_error([1.0, 3.0, 2.0], -1.0)
    0.0
    >>> round(backward_error([1.0, 2.0], -1.0), 12)
    0.333333333333
    """
    p = np.trim_zeros(np.asarray(poly, dtype=float), "f")
    value = abs(np.polyval(p, x))
    scale = float(np.polyval(np.abs(p), abs(x)))
    return 0.0 if value == 0.0 else float(value / scale)


def nearest_common_root(num: ArrayLike, den: ArrayLike) -> CommonRoot | None:
    """The zero nearest to being a root of ``den``, or the pole nearest to being a root of
    ``num``, whichever is nearer.

    Parameters
    ----------
    num, den : array_like of float
        Numerator and denominator, highest power first.

    Returns
    -------
    CommonRoot or None
        None when the numerator has no root (a constant), so no root can be shared.

    Examples
    --------
    >>> nearest_common_root([1.0, 2.0], np.poly([-2.0, -1.0, -3.0])).shared
    True
    >>> nearest_common_root([1.0, 2.2], np.poly([-2.0, -1.0, -3.0])).shared
    False
    """
    n, d = (np.trim_zeros(np.asarray(v, dtype=float), "f") for v in (num, den))
    if n.size < 2:
        return None
    candidates = [CommonRoot(complex(z), backward_error(d, z)) for z in np.roots(n)]
    candidates += [CommonRoot(complex(p), backward_error(n, p)) for p in np.roots(d)]
    return min(candidates, key=lambda c: c.error)

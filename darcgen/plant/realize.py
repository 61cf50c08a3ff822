"""Well-conditioned realizations of a SISO plant: from poles/zeros/gain and from a modal sum.

The seed VCM has poles up to 6.7e4 rad/s, so the coefficients of its 12th-order denominator span
about 60 decades; a companion form of those polynomials loses every digit before any Gramian is
computed. Everything here is built from first- and second-order sections in real modal form,
whose entries are of the size of the roots themselves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ParameterError

if TYPE_CHECKING:
    import control

__all__ = ["as_statespace", "conjugate_pairs", "from_zpk", "modal_sum"]

# Two roots closer than this (relative to their size) are treated as equal: a zero that equals
# a pole is cancelled, and a complex root must find its conjugate within it.
_ROOT_RTOL = 1e-9
# A complex root and its conjugate partner may differ by this much (relative), e.g. after a
# round trip through an eigenvalue solver; their mean is used.
_CONJ_RTOL = 1e-6


# -- input checking ----------------------------------------------------------------------------
def as_statespace(sys: Any, what: str) -> control.StateSpace:
    """Return ``sys`` as a continuous-time StateSpace, or raise ParameterError.

    Centralised so that every public function rejects the same inputs with the same words.
    """
    import control

    if not isinstance(sys, (control.StateSpace, control.TransferFunction)):
        raise ParameterError(
            f"{what} needs a control.StateSpace or control.TransferFunction, "
            f"got {type(sys).__name__}"
        )
    if isinstance(sys, control.TransferFunction):
        # before control.ss, which raises its own errors for these: ControlMIMONotImplemented
        # (without slycot) and a bare ValueError for a non-proper transfer function
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise ParameterError(f"{what} needs a SISO transfer function, got {sys.ninputs} "
                                 f"inputs and {sys.noutputs} outputs")  # fmt: skip
        num, den = (np.trim_zeros(np.atleast_1d(np.asarray(c[0][0], dtype=float)), "f")
                    for c in (sys.num, sys.den))  # fmt: skip
        if num.size > den.size:
            raise ParameterError(f"{what} needs a proper model; the transfer function's "
                                 f"numerator has degree {num.size - 1}, its denominator "
                                 f"{den.size - 1}")  # fmt: skip
        sys = control.ss(sys)
    if not control.isctime(sys):
        raise ParameterError(f"{what} needs a continuous-time model, got dt = {sys.dt}")
    return sys


def _finite_nonzero(value: Any, name: str) -> float:
    """Return ``value`` as a float, rejecting 0, inf, nan and non-numbers."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(x) or x == 0.0:
        raise ParameterError(f"{name} must be finite and nonzero, got {x}")
    return x


def _roots(values: ArrayLike, name: str) -> NDArray[np.complex128]:
    """Validate a 1-D list of (possibly complex) roots."""
    r = np.atleast_1d(np.asarray(values, dtype=complex))
    if r.ndim != 1:
        raise ParameterError(f"{name} must be a 1-D list of roots, got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ParameterError(f"{name} must be finite, got {r}")
    return r


def _split_conjugates(
    roots: NDArray[np.complex128], name: str
) -> tuple[list[float], list[complex]]:
    """Split roots into real ones and one representative (Im > 0) of each conjugate pair.

    A root counts as real when its imaginary part is below ``_ROOT_RTOL`` times its modulus.
    Raises ParameterError if a complex root has no conjugate partner, because such a model has
    no real realization.
    """
    real: list[float] = []
    upper: list[complex] = []
    lower: list[complex] = []
    for r in roots:
        if abs(r.imag) <= _ROOT_RTOL * max(abs(r), 1e-300):
            real.append(float(r.real))
        elif r.imag > 0:
            upper.append(complex(r))
        else:
            lower.append(complex(r))
    pairs: list[complex] = []
    for r in upper:
        dist = [abs(r.conjugate() - q) for q in lower]
        j = int(np.argmin(dist)) if dist else -1
        if j < 0 or dist[j] > _CONJ_RTOL * abs(r):
            raise ParameterError(f"{name}: complex root {r} has no conjugate; not a real model")
        q = lower.pop(j)
        pairs.append(complex(0.5 * (r.real + q.real), 0.5 * (r.imag - q.imag)))
    if lower:
        raise ParameterError(f"{name}: complex root {lower[0]} has no conjugate; not a real model")
    return real, pairs


# -- roots and sections ------------------------------------------------------------------------
def conjugate_pairs(
    re: Sequence[float] | ArrayLike,
    im: Sequence[float] | ArrayLike,
    real: Sequence[float] | ArrayLike = (),
) -> NDArray[np.complex128]:
    """Expand a table of conjugate pairs (and real roots) into a list of complex roots.

    Papers list a complex pair once, as ``re +- j im``; this is the one place where that
    shorthand is expanded, so the pairing cannot go wrong elsewhere.

    Parameters
    ----------
    re, im : sequence of float
        Real and imaginary parts; entry ``i`` stands for the pair ``re[i] +- j |im[i]|``.
    real : sequence of float, optional
        Additional real roots, appended after the pairs.

    Returns
    -------
    numpy.ndarray of complex
        ``[re_0 + j|im_0|, re_0 - j|im_0|, re_1 + j|im_1|, ..., real_0, real_1, ...]``.

    Raises
    ------
    ParameterError
        If ``re`` and ``im`` differ in length, or an ``im`` is zero (a real root must be listed
        in ``real``, not as a degenerate pair).

    Examples
    --------
    >>> conjugate_pairs([-1.0], [2.0], [-3.0])
    array([-1.+2.j, -1.-2.j, -3.+0.j])
    """
    re_a = np.atleast_1d(np.asarray(re, dtype=float))
    im_a = np.atleast_1d(np.asarray(im, dtype=float))
    real_a = np.atleast_1d(np.asarray(real, dtype=float))
    if re_a.shape != im_a.shape or re_a.ndim != 1:
        raise ParameterError(
            f"conjugate pairs need as many real parts as imaginary parts, "
            f"got {re_a.size} and {im_a.size}"
        )
    if np.any(im_a == 0.0):
        raise ParameterError(
            "a conjugate pair needs a nonzero imaginary part; list real roots separately"
        )
    out = np.empty(2 * re_a.size + real_a.size, dtype=complex)
    out[0 : 2 * re_a.size : 2] = re_a + 1j * np.abs(im_a)
    out[1 : 2 * re_a.size : 2] = re_a - 1j * np.abs(im_a)
    out[2 * re_a.size :] = real_a
    return out


def _cancel_common(
    zeros: NDArray[np.complex128], poles: NDArray[np.complex128]
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Remove zero/pole pairs that coincide (to ``_ROOT_RTOL``), so the realization is minimal."""
    z = list(zeros)
    p = list(poles)
    keep_z: list[complex] = []
    for zi in z:
        if p:
            d = [abs(zi - pj) for pj in p]
            j = int(np.argmin(d))
            if d[j] <= _ROOT_RTOL * max(abs(zi), abs(p[j]), 1e-300):
                p.pop(j)
                continue
        keep_z.append(zi)
    return np.array(keep_z, dtype=complex), np.array(p, dtype=complex)


def _factors(real: list[float], pairs: list[complex]) -> list[tuple[str, tuple[float, float]]]:
    """Group roots into real first/second-order factors.

    Returns a list of ``("pair", (sigma, omega))``, ``("real2", (r1, r2))`` or
    ``("real1", (r, 0))`` entries, sorted by root modulus so that zeros and poles of similar
    size end up in the same section (this keeps each section's gain near 1).
    """
    out: list[tuple[str, tuple[float, float]]] = [("pair", (p.real, p.imag)) for p in pairs]
    rs = sorted(real, key=abs)
    while len(rs) >= 2:
        out.append(("real2", (rs.pop(0), rs.pop(0))))
    if rs:
        out.append(("real1", (rs[0], 0.0)))

    return sorted(out, key=_size)


def _size(f: tuple[str, tuple[float, float]]) -> float:
    """Modulus of a factor's roots (the larger one for two real roots)."""
    kind, (x, y) = f
    return math.hypot(x, y) if kind == "pair" else max(abs(x), abs(y))


def _poly(factor: tuple[str, tuple[float, float]] | None) -> NDArray[np.float64]:
    """Monic real polynomial (highest power first) of one factor; ``None`` is the constant 1."""
    if factor is None:
        return np.array([1.0])
    kind, (x, y) = factor
    if kind == "pair":
        return np.array([1.0, -2.0 * x, x * x + y * y])
    if kind == "real2":
        return np.array([1.0, -(x + y), x * y])
    return np.array([1.0, -x])


def _section(
    den: tuple[str, tuple[float, float]], num: tuple[str, tuple[float, float]] | None
) -> tuple[NDArray[np.float64], ...]:
    """Real modal realization (A, B, C, D) of one section num(s)/den(s), both monic.

    The state matrix holds the roots themselves (``[[sigma, omega], [-omega, sigma]]`` for a
    complex pair, ``[[p1, kappa], [0, p2]]`` for two real poles), never polynomial
    coefficients, and B and C are scaled to equal norm; that is what keeps the cascade well
    conditioned however widely the roots are spread.
    """
    kind, (x, y) = den
    dpoly = _poly(den)
    npoly = _poly(num)
    if npoly.size > dpoly.size:  # pragma: no cover - excluded by the pairing in from_zpk
        raise ParameterError("a section numerator has higher degree than its denominator")
    # Strictly proper remainder r(s) = num(s) - d * den(s), d = 1 when biproper.
    d = 1.0 if npoly.size == dpoly.size else 0.0
    rem = np.pad(npoly, (dpoly.size - npoly.size, 0)) - d * dpoly
    rem = rem[1:]  # drop the (now zero) leading coefficient
    if kind == "real1":
        a = np.array([[x]])
        c_raw = np.array([rem[-1]])
    else:
        beta1, beta0 = rem[-2], rem[-1]
        if kind == "pair":
            # (sI - A)^{-1} [0, 1]^T = [omega, s - sigma]^T / den(s)
            a = np.array([[x, y], [-y, x]])
            c_raw = np.array([(beta0 + beta1 * x) / y, beta1])
        else:
            # A = [[p1, kappa], [0, p2]]: (sI - A)^{-1} [0, 1]^T = [kappa, s - p1]^T / den(s)
            kappa = max(abs(x), abs(y)) or 1.0
            a = np.array([[x, kappa], [0.0, y]])
            c_raw = np.array([(beta0 + beta1 * x) / kappa, beta1])
    nb = a.shape[0]
    b_raw = np.zeros(nb)
    b_raw[-1] = 1.0
    g = math.sqrt(float(np.linalg.norm(c_raw))) or 1.0
    return a, (b_raw * g).reshape(nb, 1), (c_raw / g).reshape(1, nb), np.array([[d]])


def _section_peak(sec: tuple[NDArray[np.float64], ...]) -> float:
    """Rough peak gain of one section, sampled around its poles (only used to share the gain)."""
    a, b, c, d = sec
    lam = np.linalg.eigvals(a)
    w0 = float(np.max(np.abs(lam))) or 1.0  # a double integrator: any frequency will do
    freqs = np.concatenate([w0 * np.array([0.1, 0.5, 0.9, 1.0, 1.1, 2.0, 10.0]), np.abs(lam.imag)])
    eye = np.eye(a.shape[0])
    peak = abs(float(d[0, 0]))
    for w in freqs[freqs > 0]:
        val = abs((c @ np.linalg.solve(1j * w * eye - a, b))[0, 0] + d[0, 0])
        if math.isfinite(val):
            peak = max(peak, val)
    return peak if peak > 0 else 1.0


def from_zpk(zeros: ArrayLike, poles: ArrayLike, gain: float) -> control.StateSpace:
    """Real, minimal, well-conditioned state-space model of ``gain * prod(s - z) / prod(s - p)``.

    The model is a cascade of first- and second-order sections in real modal form (each
    section holds the roots, not polynomial coefficients), with zeros paired to poles of
    similar size and the gain shared so that every section has a peak gain of the same order.
    This is exact in the roots and stays accurate when the roots span many decades, where a
    companion form of the expanded polynomials would not (the VCM's coefficients span ~1e60).

    Parameters
    ----------
    zeros : array_like of complex
        Finite zeros; complex ones must come in conjugate pairs. ``len(zeros) <= len(poles)``;
        equality gives a biproper model with feedthrough ``D = gain``.
    poles : array_like of complex
        Poles (at least one); complex ones in conjugate pairs.
    gain : float
        The zpk gain ``k`` (ratio of the leading coefficients of numerator and denominator).

    Returns
    -------
    control.StateSpace
        Order ``len(poles)`` minus the number of zeros that coincide with a pole (those are
        cancelled so that the realization is minimal).

    Raises
    ------
    ParameterError
        Improper model (more zeros than poles), no poles, zero or non-finite gain, or complex
        roots without conjugates.

    Examples
    --------
    >>> sys = from_zpk([-1.0], [-2.0, -3.0 + 4.0j, -3.0 - 4.0j], 5.0)
    >>> sys.nstates
    3
    """
    import control

    z = _roots(zeros, "zeros")
    p = _roots(poles, "poles")
    k = _finite_nonzero(gain, "gain")
    if p.size == 0:
        raise ParameterError("a plant needs at least one pole")
    if z.size > p.size:
        raise ParameterError(
            f"improper model: {z.size} zeros but only {p.size} poles (need zeros <= poles)"
        )
    # check realness before cancelling, so the messages refer to the caller's roots
    _split_conjugates(z, "zeros")
    _split_conjugates(p, "poles")
    z, p = _cancel_common(z, p)
    if p.size == 0:
        raise ParameterError("every pole is cancelled by a zero; the plant is a static gain")
    pole_f = _factors(*_split_conjugates(p, "poles"))
    zero_f = _factors(*_split_conjugates(z, "zeros"))

    # Pair numerator factors with denominator factors of no lower degree, both sorted by size:
    # second-order zero factors go to second-order pole factors (there are always enough),
    # a leftover first-order zero to a pole factor that is still free.
    def degree(f: tuple[str, tuple[float, float]]) -> int:
        return 1 if f[0] == "real1" else 2

    nums: list[tuple[str, tuple[float, float]] | None] = [None] * len(pole_f)
    quad_slots = [i for i, f in enumerate(pole_f) if degree(f) == 2]
    zq = [f for f in zero_f if degree(f) == 2]
    zl = [f for f in zero_f if degree(f) == 1]
    # assign each quadratic zero factor to the closest-in-size free quadratic pole factor
    for f in zq:
        size = _size(f)
        best = min(
            (i for i in quad_slots if nums[i] is None),
            key=lambda i: abs(math.log(max(_size(pole_f[i]), 1e-300) / max(size, 1e-300))),
        )
        nums[best] = f
    for f in zl:
        free = [i for i in range(len(pole_f)) if nums[i] is None]
        best = min(
            free,
            key=lambda i: abs(
                math.log(max(_size(pole_f[i]), 1e-300) / max(abs(f[1][0]), 1e-300))
            ),
        )
        nums[best] = f

    sections = [_section(df, nf) for df, nf in zip(pole_f, nums, strict=True)]
    # Share the gain: normalise each section to unit peak gain, then give each the same share
    # of what is left (sign on the first section).
    peaks = [_section_peak(s) for s in sections]
    total = abs(k) * math.prod(peaks)
    share = total ** (1.0 / len(sections))
    a_tot = np.zeros((0, 0))
    b_tot = np.zeros((0, 1))
    c_tot = np.zeros((1, 0))
    d_tot = np.array([[1.0]])
    for i, ((a, b, c, d), pk) in enumerate(zip(sections, peaks, strict=True)):
        f = share / pk
        sgn = math.copysign(1.0, k) if i == 0 else 1.0
        sf = math.sqrt(f)
        b, c, d = b * sf, c * (sf * sgn), d * (f * sgn)
        # series connection: previous output drives this section
        n0, n1 = a_tot.shape[0], a.shape[0]
        a_new = np.zeros((n0 + n1, n0 + n1))
        a_new[:n0, :n0] = a_tot
        a_new[n0:, :n0] = b @ c_tot
        a_new[n0:, n0:] = a
        b_tot = np.vstack([b_tot, b @ d_tot])
        c_tot = np.hstack([d @ c_tot, c])
        d_tot = d @ d_tot
        a_tot = a_new
    return control.ss(a_tot, b_tot, c_tot, d_tot)


def modal_sum(residues: ArrayLike, omegas: ArrayLike, zetas: ArrayLike) -> control.StateSpace:
    r"""State-space model of a sum of second-order modes.

    .. math:: G(s) = \sum_i \frac{A_i}{s^2 + 2 \zeta_i \omega_i s + \omega_i^2}

    This is how structural models (and the seed paper's VCM equation) are usually written.
    Each mode becomes a 2x2 block in the scaled coordinates ``(omega y, y')``, whose entries
    are of the size of ``omega`` (not ``omega**2``), with B and C of equal magnitude; a mode
    with ``omega = 0`` is a rigid-body double integrator. Modes with the same ``(omega, zeta)``
    are merged and modes with ``A_i = 0`` dropped, so the realization is minimal.

    Parameters
    ----------
    residues : array_like of float
        Modal constants ``A_i`` (output units per input unit times rad^2/s^2).
    omegas : array_like of float
        Natural frequencies ``omega_i >= 0``, rad/s.
    zetas : array_like of float
        Damping ratios ``zeta_i`` (any real value; ``zeta > 1`` gives two real poles).

    Returns
    -------
    control.StateSpace
        Strictly proper, order twice the number of distinct nonzero modes.

    Raises
    ------
    ParameterError
        Lengths differ, a negative or non-finite frequency, or no nonzero mode.

    Examples
    --------
    >>> g = modal_sum([4.0], [2.0], [0.5])
    >>> round(float(control.dcgain(g)), 12)
    1.0
    """
    import control

    res = np.atleast_1d(np.asarray(residues, dtype=float))
    om = np.atleast_1d(np.asarray(omegas, dtype=float))
    ze = np.atleast_1d(np.asarray(zetas, dtype=float))
    if not (res.shape == om.shape == ze.shape) or res.ndim != 1:
        raise ParameterError(
            f"modal_sum needs equally long residues, omegas and zetas, "
            f"got {res.size}, {om.size} and {ze.size}"
        )
    if not (np.all(np.isfinite(res)) and np.all(np.isfinite(om)) and np.all(np.isfinite(ze))):
        raise ParameterError("modal_sum: residues, omegas and zetas must be finite")
    if np.any(om < 0):
        raise ParameterError(f"modal_sum: natural frequencies must be >= 0, got {om}")
    merged: dict[tuple[float, float], float] = {}
    for ai, wi, zi in zip(res, om, ze, strict=True):
        key = (float(wi), float(zi) if wi > 0 else 0.0)
        merged[key] = merged.get(key, 0.0) + float(ai)
    modes = [(w, z, a) for (w, z), a in merged.items() if a != 0.0]
    if not modes:
        raise ParameterError("modal_sum: every residue is zero; there is no plant")
    n = 2 * len(modes)
    a_m = np.zeros((n, n))
    b_m = np.zeros((n, 1))
    c_m = np.zeros((1, n))
    for i, (w, z, a) in enumerate(modes):
        j = 2 * i
        if w > 0:
            # x = (omega y, y'):  (sI - A)^{-1} [0, 1]^T = [omega, s]^T / (s^2 + 2 z w s + w^2)
            a_m[j : j + 2, j : j + 2] = [[0.0, w], [-w, -2.0 * z * w]]
            g = math.sqrt(abs(a) / w)
            b_m[j + 1, 0] = g
            c_m[0, j] = math.copysign(g, a)
        else:
            a_m[j, j + 1] = 1.0
            g = math.sqrt(abs(a))
            b_m[j + 1, 0] = g
            c_m[0, j] = math.copysign(g, a)
    return control.ss(a_m, b_m, c_m, np.zeros((1, 1)))

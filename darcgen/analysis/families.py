"""Uncertain plant families for Monte Carlo runs, as data: the parameter box and perturbed modes.

* "box": the design model's structure with theta uniform in the parameter box
  (:func:`box_member`; the box of relative half-width r is :func:`theta_box`).
* "modal": the truth plant written as its modes (:func:`modal_form`): the part with poles on
  the imaginary axis (a rigid body, an integrator; "mode 0", natural frequency 0), then each
  pole or pair right of it (an unstable mode, e.g. a magnetic levitation's), then each stable
  complex pair or real pole, each group by natural frequency. A member scales every mode's
  natural frequency, damping ratio and modal gain by its own factor, and the whole plant by a
  loop-gain factor (:meth:`ModalForm.perturbed`). A rigid body keeps its double integrator
  (0 times any factor is 0); only its gain changes. An unstable mode moves as a stable one does,
  mirrored: its pole p (right of the axis) to p times the frequency factor.

A :class:`Family` holds the factors: ranges sampled uniformly and independently (one range for
every mode, or one per mode), or listed members reproduced exactly (no sampling). Frequency
scaling keeps each mode's residues, as in ``G = sum A_i / (s^2 + 2 xi_i omega_i s + omega_i^2)``
with the modal constants fixed up to ``omega_d``: a 10 % lower first resonance raises the static
gain by about 11 %, so the family varies the gain as well as the resonances.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ParameterError
from ..plant import observer_form
from ..reduction import additive_split, growing_split

if TYPE_CHECKING:
    import control

__all__ = ["Family", "Member", "ModalForm", "box_member", "modal_form", "perturb_full",
           "scale_modes", "theta_box"]  # fmt: skip

Array = NDArray[np.float64]
Range = tuple[float, float]

#: A perturbed resonance's damping ratio is capped here, so that it stays a resonance.
ZETA_MAX = 0.999

#: Eigenvectors worse conditioned than this mean repeated stable poles (no modal form).
_EIGVEC_COND_MAX = 1e10


def theta_box(theta: ArrayLike, box: float) -> tuple[Array, Array]:
    """``theta -+ box |theta|``: the parameter box of relative half-width ``box``."""
    th = np.asarray(theta, dtype=float)
    if not 0.0 < box < 1.0:
        raise ParameterError(f"relative box half-width must be in (0, 1), got {box}")
    return th - box * np.abs(th), th + box * np.abs(th)


def box_member(lo: ArrayLike, hi: ArrayLike, n: int, m: int,
               rng: np.random.Generator) -> control.StateSpace:  # fmt: skip
    """A plant of order ``n`` (numerator degree ``m``) with theta drawn uniformly in [lo, hi].

    theta is ``(-a, b)`` of method.md section 1, followed by any entries (sigma) that do not
    shape the plant but are drawn all the same, so the stream of random numbers depends on the
    box alone. Returned in observer canonical form, whose matrices hold the coefficients
    themselves (well scaled in internal units). Some draws are open-loop unstable (a lightly
    damped zero pair almost on a pole pair splits when the coefficients move independently);
    the controllers must cope with that.
    """
    import control

    draw = rng.uniform(np.asarray(lo, float), np.asarray(hi, float))
    a_m, b_m, c_m = observer_form(-draw[:n], draw[n : n + m + 1])
    return control.ss(a_m, b_m, c_m, np.zeros((1, 1)))


@dataclass(frozen=True)
class ModalForm:
    """``G = d + G_0 + G_r + sum_i G_i``: a plant as its modes.

    Attributes
    ----------
    rigid : control.StateSpace or None
        ``G_0``, the poles on the imaginary axis (mode 0 when present).
    poles, residues : ndarray of complex
        The stable modes by natural frequency: the upper pole of a pair, or a real pole, and
        its residue.
    d : float
        The feedthrough.
    growing, growing_residues : ndarray of complex
        The modes right of the axis (``G_r``), mirrored (s -> -s, so stable and written as
        ``poles`` are), by natural frequency; they come after mode 0 and before ``poles``.
    """

    rigid: control.StateSpace | None
    poles: NDArray[np.complex128]
    residues: NDArray[np.complex128]
    d: float
    growing: NDArray[np.complex128] = field(default_factory=lambda: np.zeros(0, complex))
    growing_residues: NDArray[np.complex128] = field(
        default_factory=lambda: np.zeros(0, complex))

    @property
    def count(self) -> int:
        """The number of modes (the rigid part counts one)."""
        return self.poles.size + self.growing.size + (self.rigid is not None)

    def describe(self) -> str:
        """``"a rigid-body part and 3 resonances"``: how the modes are counted, for messages."""
        pairs = int(np.sum(self.poles.imag > 0))
        parts = ["a rigid-body part"] if self.rigid is not None else []
        growing = self.growing.size
        parts += [f"{growing} unstable mode{'s' * (growing != 1)}"] if growing else []
        parts += [f"{pairs} resonance{'s' * (pairs != 1)}"] if pairs else []
        reals = self.poles.size - pairs
        parts += [f"{reals} real pole{'s' * (reals != 1)}"] if reals else []
        return " and ".join(parts)

    def perturbed(self, frequency: ArrayLike, damping: ArrayLike, gain: ArrayLike,
                  loop_gain: float = 1.0) -> control.StateSpace:  # fmt: skip
        """The plant with mode i's natural frequency, damping ratio and gain multiplied by the
        given factors (scalars apply to every mode), and the whole plant by ``loop_gain``.

        Residues are kept under frequency and damping changes; a resonance's damping is capped
        at :data:`ZETA_MAX`; a real pole's damping factor has no effect.

        Raises
        ------
        ParameterError
            A factor vector of the wrong length, or a non-positive frequency or damping factor.
        """
        import control

        f, z, g = (_per_mode(name, v, self) for name, v in
                   (("frequency", frequency), ("damping", damping), ("gain", gain)))  # fmt: skip
        if np.any(f <= 0) or np.any(z <= 0):
            raise ParameterError("frequency and damping factors must be positive")
        first = int(self.rigid is not None)
        stable = first + self.growing.size
        a, b, c = _moved(self.poles, self.residues, f[stable:], z[stable:], g[stable:])
        if self.growing.size:  # mirrored back: (-A, B, -C) realizes H(-s)
            ag, bg, cg = _moved(self.growing, self.growing_residues, f[first:stable],
                                z[first:stable], g[first:stable])  # fmt: skip
            a, b, c = _block_diag(-ag, a), np.vstack([bg, b]), np.hstack([-cg, c])
        if self.rigid is not None:
            u = self.rigid
            a = _block_diag(np.asarray(u.A, float), a)
            b = np.vstack([np.asarray(u.B, float), b])
            c = np.hstack([g[0] * np.asarray(u.C, float), c])
        if loop_gain != 1.0:
            c = loop_gain * c
        return control.ss(a, b, c, [[loop_gain * self.d]])


def _moved(p: NDArray[np.complex128], r: NDArray[np.complex128], f: Array, z: Array,
           g: Array) -> tuple[Array, Array, Array]:  # fmt: skip
    """The modal blocks of the stable modes ``p`` (residues ``r``) with their natural frequency,
    damping (capped at :data:`ZETA_MAX`) and gain scaled by ``f``, ``z``, ``g``."""
    omega = np.abs(p) * f
    pair = p.imag > 0
    zeta = np.where(pair, np.minimum(-p.real / np.abs(p) * z, ZETA_MAX), 1.0)
    moved = np.where(pair, -zeta * omega + 1j * omega * np.sqrt(1.0 - zeta**2), -omega)
    return _modal_blocks(moved, r * g)


def _per_mode(name: str, value: ArrayLike, form: ModalForm) -> Array:
    """``value`` as one entry per mode (a scalar serves every mode); else a ParameterError."""
    v = np.asarray(value, dtype=float)
    if v.ndim != 0 and v.size != form.count:
        raise ParameterError(f"{name} has {v.size} per-mode entries, but the plant has "
                             f"{form.count} modes ({form.describe()}, by natural frequency)")
    return np.broadcast_to(v.ravel() if v.ndim else v, (form.count,)).copy()


def _block_diag(a1: Array, a2: Array) -> Array:
    n1, n2 = a1.shape[0], a2.shape[0]
    out = np.zeros((n1 + n2, n1 + n2))
    out[:n1, :n1], out[n1:, n1:] = a1, a2
    return out


def modal_form(sys: control.StateSpace) -> ModalForm:
    """The modes of a SISO plant (see :class:`ModalForm`).

    Raises
    ------
    ParameterError
        Repeated stable poles (no diagonal modal form), or a model that is not SISO.
    """
    import control

    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ParameterError("a modal family needs a SISO plant")
    unstable, stable = additive_split(sys)
    scale = float(np.max(np.abs(np.linalg.eigvals(np.asarray(sys.A, float))), initial=0.0))
    axis, growing = growing_split(unstable, scale)
    poles, residues = _modes(stable)
    mirrored = _modes(control.ss(-np.asarray(growing.A), growing.B, -np.asarray(growing.C), 0.0))
    return ModalForm(axis if axis.nstates else None, poles, residues,
                     float(np.asarray(sys.D)[0, 0]), *mirrored)  # fmt: skip


def _modes(sys: control.StateSpace) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """The poles (the upper of a pair; a real pole once) and residues of a plant with distinct
    stable poles, by natural frequency; a ParameterError for a repeated pole."""
    a, b, c = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
    lam, vec = np.linalg.eig(a)
    if lam.size and np.linalg.cond(vec) > _EIGVEC_COND_MAX:
        raise ParameterError("a modal family needs distinct poles off the imaginary axis; the "
                             "plant has a repeated one")  # fmt: skip
    residues = (c @ vec)[0] * np.linalg.solve(vec, b)[:, 0] if lam.size else lam
    keep = lam.imag >= 0  # a pair by its upper pole; a real pole once
    poles, residues = lam[keep], residues[keep]
    poles = np.where(poles.imag > 0, poles, poles.real + 0j)
    residues = np.where(poles.imag > 0, residues, residues.real + 0j)
    order = np.argsort(np.abs(poles), kind="stable")
    return poles[order], residues[order]


def _modal_blocks(poles: NDArray[np.complex128],
                  residues: NDArray[np.complex128]) -> tuple[Array, Array, Array]:  # fmt: skip
    """Real modal realization of ``sum 2 Re(R / (s - p))`` over pairs and ``R / (s - p)`` over
    real poles (a 2x2 or 1x1 block each, B and C of equal size)."""
    sizes = [2 if p.imag > 0 else 1 for p in poles]
    n = sum(sizes)
    a_m, b_m, c_m = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n))
    j = 0
    for size, p, r in zip(sizes, poles, residues, strict=True):
        if size == 1:
            g = float(np.sqrt(abs(r.real))) or 1.0
            a_m[j, j], b_m[j, 0], c_m[0, j] = p.real, g, r.real / g
            j += 1
            continue
        sigma, omega = p.real, p.imag
        # 2 Re(R / (s - p)) = (beta1 s + beta0) / den; (sI - A)^-1 [0, 1]^T = [omega, s - sigma]
        beta1, beta0 = 2.0 * r.real, -2.0 * (r * np.conj(p)).real
        c_raw = np.array([(beta0 + beta1 * sigma) / omega, beta1])
        g = float(np.sqrt(np.linalg.norm(c_raw))) or 1.0
        a_m[j : j + 2, j : j + 2] = [[sigma, omega], [-omega, sigma]]
        b_m[j + 1, 0] = g
        c_m[0, j : j + 2] = c_raw / g
        j += 2
    return a_m, b_m, c_m


@dataclass(frozen=True)
class Member:
    """One listed member of a modal family: per-mode factors (empty: 1 for every mode) and
    the loop-gain factor."""

    frequency: tuple[float, ...]
    damping: tuple[float, ...]
    gain: tuple[float, ...]
    loop_gain: float = 1.0


@dataclass(frozen=True)
class Family:
    """A Monte Carlo plant family as data (factors, not the file's relative changes).

    Attributes
    ----------
    kind : {"box", "modal"}
    frequency, damping, gain : tuple of (lo, hi)
        Factor ranges of the modes' natural frequencies, damping ratios and gains: one range
        for every mode, or one per mode ("modal").
    loop_gain : (lo, hi)
        Factor range of the whole plant's gain (both kinds).
    members : tuple of Member
        Listed members ("modal"): the family is exactly these plants, nothing is sampled.
    """

    kind: str
    frequency: tuple[Range, ...] = ((1.0, 1.0),)
    damping: tuple[Range, ...] = ((1.0, 1.0),)
    gain: tuple[Range, ...] = ((1.0, 1.0),)
    loop_gain: Range = (1.0, 1.0)
    members: tuple[Member, ...] = ()

    @property
    def size(self) -> int | None:
        """The number of listed members; None for a sampled family (any number of draws)."""
        return len(self.members) or None

    def modal_member(self, form: ModalForm, index: int,
                     rng: np.random.Generator) -> control.StateSpace:  # fmt: skip
        """Member ``index``: listed, or drawn from ``rng`` (every mode's frequency factor, then
        every damping factor, then every gain factor, then the loop gain).

        Raises
        ------
        ParameterError
            Per-mode ranges or listed vectors whose length is not the number of modes, or an
            index beyond the listed members.
        """
        if self.members:
            if not 0 <= index < len(self.members):
                raise ParameterError(f"the family lists {len(self.members)} members; there is "
                                     f"no member {index}")  # fmt: skip
            m = self.members[index]
            return form.perturbed(m.frequency or 1.0, m.damping or 1.0, m.gain or 1.0,
                                  m.loop_gain)  # fmt: skip
        frequency, damping, gain = (_draw(name, ranges, form, rng) for name, ranges in
                                    (("frequency", self.frequency), ("damping", self.damping),
                                     ("gain", self.gain)))  # fmt: skip
        return form.perturbed(frequency, damping, gain, float(rng.uniform(*self.loop_gain)))

    def loop_scaled(self, sys: control.StateSpace,
                    rng: np.random.Generator) -> control.StateSpace:  # fmt: skip
        """``sys`` times a loop-gain factor drawn from ``rng`` (the "box" kind)."""
        import control

        k = float(rng.uniform(*self.loop_gain))
        return sys if k == 1.0 else control.ss(sys.A, sys.B, k * np.asarray(sys.C),
                                               k * np.asarray(sys.D))  # fmt: skip


def _draw(name: str, ranges: tuple[Range, ...], form: ModalForm,
          rng: np.random.Generator) -> Array:  # fmt: skip
    """One factor per mode, uniform in its range (a single range serves every mode)."""
    lo, hi = np.array(ranges, dtype=float).T
    lo, hi = (_per_mode(name, v if v.size > 1 else v[0], form) for v in (lo, hi))
    return rng.uniform(lo, hi)


def scale_modes(
    full: control.StateSpace, omega_factors: ArrayLike, zeta_factors: ArrayLike
) -> control.StateSpace:
    """The full model with mode i's omega_i and zeta_i multiplied by the given factors.

    Modes are ordered by natural frequency (see :func:`modal_form`); residues and the
    feedthrough are kept. Scalars apply to every mode.
    """
    return modal_form(full).perturbed(omega_factors, zeta_factors, 1.0)


def perturb_full(
    full: control.StateSpace, frac: float, rng: np.random.Generator
) -> control.StateSpace:
    """:func:`scale_modes` with independent factors drawn uniformly in [1 - frac, 1 + frac]."""
    if not 0.0 <= frac < 1.0:
        raise ParameterError(f"perturbation fraction must be in [0, 1), got {frac}")
    band = ((1.0 - frac, 1.0 + frac),)
    return Family("modal", band, band).modal_member(modal_form(full), 0, rng)

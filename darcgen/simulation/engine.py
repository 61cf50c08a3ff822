"""Closed-loop simulation of a generated controller against a linear SISO plant.

The question a simulation answers is "does the controller as generated (the NumPy module, or the
C that goes to firmware) track and stay stable on this plant?", so the simulator drives the
generated code itself through a small :class:`Controller` protocol and adds as little of its
own as possible:

* ``mode="continuous"``: plant and controller integrated jointly by fixed-step classical RK4
  (the continuous-time design of method.md, e.g. to check its certificates numerically);
* ``mode="sampled"``: the plant is discretised exactly (zero-order hold at Ts) and the
  controller is advanced by its own ``step``, the function firmware calls from its sampling
  interrupt (the implementation that actually runs).

Whenever the controller is a :class:`~darcgen.build.ctypes_controller.CController` with the
harness linked in, the whole loop runs in C (one call); otherwise an equivalent Python loop
drives the controller's methods.  Both engines consume the same
:class:`~darcgen.build.ctypes_controller.HarnessInput`.

Numerical trouble is an outcome, not an error: a run that diverges (NaN, inf, or a signal beyond
``max_abs``), whose algebraic loop cannot be resolved, or whose envelope grows
(:mod:`~darcgen.simulation.verdict`) returns a :class:`SimulationResult` with ``stable=False``
and its ``verdict`` and ``criterion``; exceptions are reserved for invalid inputs.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from ..build.ctypes_controller import (
    STATUS_DIVERGED,
    STATUS_LOOP,
    STATUS_OK,
    STATUS_TEXT,
    CController,
    HarnessInput,
    HarnessRun,
)
from ..build.identifier import IdentifierRun
from ..certificates import vector
from ..discretization import DEFAULT_METHOD, check_method
from ..exceptions import ParameterError
from ..identification import is_due
from ..plant import as_statespace, from_zpk
from .controllers import Controller
from .signals import Signal, sample
from .verdict import Verdict, envelope_verdict, stopped_verdict

__all__ = ["SimulationResult", "simulate"]

#: Integration steps of one run (t_final / dt): a bound on time and memory.
MAX_STEPS = 10**7


MODES = ("continuous", "sampled")
ENGINES = ("auto", "c", "python")



# -- result -------------------------------------------------------------------------------------


@dataclass
class SimulationResult:
    """Traces of one closed-loop run; every array has time as its last axis.

    Attributes
    ----------
    time : (T,)
        Recorded instants (every ``record_every``-th step; truncated at a divergence).
    y : (T,)
        Measured output ``C x + D u + w``: the value the controller saw (with multirate M,
        the controller reads every M-th and holds it).
    u : (T,)
        Plant input (sampled mode: the value held over the following interval).
    yr : (T,)
        Reference y_r (the derivatives are not kept).
    e : (T,)
        Tracking error ``y - yr`` of the measured output.
    z : (NSTEPS, T)
        Error variables z_1..z_N.
    theta_hat : (NTHETA, T)
        Parameter estimates.
    x : (NX, T) or None
        Controller state, when ``record_x`` was requested.
    stable : bool
        True only when the verdict is ``"stable"``: False when the run stopped early
        (divergence or an unresolved algebraic loop) or its envelope grows.
    diverged_at : float or None
        Time at which the run stopped, None when it completed.
    mode, dt, engine : str, float, str
        ``"continuous"``/``"sampled"``, RK4 step or the input's update period (the sampling
        period, divided by the multirate factor), ``"c"``/``"python"``.
    message : str
        Why the run stopped, or ``"completed"``, or how a growing run grew.
    verdict, criterion, growth_rate : str, str, float
        ``"stable"``, ``"growing"``, ``"diverged"`` or ``"loop"``; the rule it was reached by;
        the fitted growth rate of the envelope (per time unit, NaN for a stopped run).
    x_final, xp_final : ndarray
        Controller and plant states at the last step reached.
    fits : int
        With an identifier: the fits it used (method.md §23).
    """

    time: np.ndarray
    y: np.ndarray
    u: np.ndarray
    yr: np.ndarray
    e: np.ndarray
    z: np.ndarray
    theta_hat: np.ndarray
    x: np.ndarray | None
    stable: bool
    diverged_at: float | None
    mode: str
    dt: float
    engine: str = "python"
    message: str = STATUS_TEXT[STATUS_OK]
    verdict: str = "stable"
    criterion: str = ""
    growth_rate: float = float("nan")
    x_final: np.ndarray | None = None
    xp_final: np.ndarray | None = None
    fits: int = 0

    def plot(self, ax: Any = None) -> Any:
        """Plot y with y_r, e and u against time (matplotlib, imported only here).

        Parameters
        ----------
        ax
            None (a new figure with three stacked axes), a sequence of three axes, or a single
            axes (y and y_r only).

        Returns
        -------
        list of matplotlib.axes.Axes
        """
        if ax is None:
            import matplotlib.pyplot as plt

            _, ax = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
        axes = list(np.atleast_1d(np.asarray(ax, dtype=object)).ravel())
        axes[0].plot(self.time, self.y, label="y")
        axes[0].plot(self.time, self.yr, "--", label="y_r")
        axes[0].set_ylabel("output")
        axes[0].legend(loc="best")
        if len(axes) >= 3:
            axes[1].plot(self.time, self.e)
            axes[1].set_ylabel("e = y - y_r")
            axes[2].plot(self.time, self.u)
            axes[2].set_ylabel("u")
        axes[-1].set_xlabel("t")
        if not self.stable and self.diverged_at is not None:
            for a in axes:
                a.axvline(self.diverged_at, color="r", lw=0.8)
            axes[0].set_title(f"{self.mode}: {self.message} at t = {self.diverged_at:g}")
        return axes


# -- inputs -------------------------------------------------------------------------------------


def plant_matrices(sys: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A, B, C, D) of a continuous-time SISO python-control model, B and C as 1-D arrays."""
    sys = as_statespace(sys, "plant")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ParameterError(
            f"plant has {sys.ninputs} inputs and {sys.noutputs} outputs; expected a SISO system"
        )
    a = np.asarray(sys.A, dtype=float)
    b = np.asarray(sys.B, dtype=float).reshape(-1)
    c = np.asarray(sys.C, dtype=float).reshape(-1)
    d = float(np.asarray(sys.D, dtype=float).reshape(()))
    return a, b, c, d


def _zoh(a: np.ndarray, b: np.ndarray, ts: float,
         frac: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Exact zero-order-hold discretisation, with the input switching ``frac`` into the period.

    Over ``[t_j, t_j + frac)`` the plant sees the older input, over ``[t_j + frac, t_{j+1})``
    the newer: ``x_{j+1} = Ad x_j + Bd0 u_new + Bd1 u_old`` (the modified ZOH of a fractional
    input delay; ``frac = 0`` is the plain ZOH, Bd1 = 0). Ad and Bd0 come from the exponential
    of the augmented matrix [[A, B], [0, 0]] over ``Ts - frac``, the full period from a second
    one over ``frac`` multiplied on (the two commute), so Bd0 + Bd1 is the plain ZOH's Bd.

    Cached (read-only results): sweeps over controller parameters reuse one plant and Ts, and
    the expm can cost more than the whole C run.
    """
    a = np.ascontiguousarray(a, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    return _zoh_cached(a.tobytes(), b.tobytes(), a.shape[0], float(ts), float(frac))


@functools.lru_cache(maxsize=16)
def _zoh_cached(a: bytes, b: bytes, n: int, ts: float,
                frac: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = np.frombuffer(a).reshape(n, n)
    m[:n, n] = np.frombuffer(b)
    late = scipy.linalg.expm(m * (ts - frac))
    whole = late @ scipy.linalg.expm(m * frac) if frac else late
    ad, bd0 = whole[:n, :n].copy(), late[:n, n].copy()
    bd1 = whole[:n, n] - bd0
    for v in (ad, bd0, bd1):
        v.setflags(write=False)
    return ad, bd0, bd1


def _split_delay(delay: float, ts: float) -> tuple[int, float]:
    """``delay = whole Ts + frac`` with ``0 <= frac < Ts`` (a frac within 1e-9 Ts of a sample
    boundary is rounded onto it, so 0.5 ms at 0.1 ms is 5 whole samples, not 4 and 0.1 ms)."""
    whole = int(np.floor(delay / ts + 1e-9))
    frac = delay - whole * ts
    return whole, 0.0 if frac < 1e-9 * ts else frac


_Loop = tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]  # A, B, C, D, xp0


def sampled_plant(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float, ts: float,
                   delay: float, xp0: np.ndarray, u_prev: float) -> _Loop:  # fmt: skip
    """The discrete plant the sampled loop runs: ``(Ad, Bd, C, D, xp0)``.

    Without a delay, the ZOH of the plant. With an input delay ``whole Ts + frac``, the plant
    state is augmented by a shift register of the last ``whole + 1`` inputs
    ``(u_{j-1}, ..., u_{j-whole-1})``: over ``[t_j, t_{j+1})`` the plant sees ``u_{j-whole-1}``
    until ``t_j + frac`` and ``u_{j-whole}`` after, which the modified ZOH (:func:`_zoh`) makes
    exact. The measurement ``C x_j + D u_{j-whole-1}`` (the input the plant holds just before
    ``t_j``) becomes part of C, so the augmented plant has no feedthrough and the same loop
    (Python or C harness) runs it unchanged. The register starts full of ``u_prev``.
    """
    if delay == 0.0:
        ad, bd, _ = _zoh(a, b, ts)
        return ad, bd, c, d, xp0
    whole, frac = _split_delay(delay, ts)
    n, r = a.shape[0], whole + 1
    phi, gam0, gam1 = _zoh(a, b, ts, frac)
    ad = np.zeros((n + r, n + r))
    ad[:n, :n] = phi
    ad[:n, n + r - 1] += gam1  # u_{j-whole-1}: the oldest register entry
    if whole:
        ad[:n, n + whole - 1] += gam0  # u_{j-whole}
    ad[n + 1 :, n : n + r - 1] = np.eye(r - 1)  # shift: u_{j-i} -> u_{j-i-1}
    bd = np.zeros(n + r)
    bd[n] = 1.0  # u_j enters the register
    if not whole:
        bd[:n] = gam0
    c_aug = np.concatenate([c, np.zeros(r)])
    c_aug[-1] = d
    return ad, bd, c_aug, 0.0, np.concatenate([xp0, np.full(r, u_prev)])


def pade_plant(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float, delay: float,
               order: int, dt: float, xp0: np.ndarray) -> _Loop:  # fmt: skip
    """The plant behind a Pade approximant of ``e^{-s delay}`` of ``order`` (continuous mode).

    The approximant's states come after the plant's and start at rest. RK4 at ``dt`` must
    resolve its fastest pole (``dt |lambda| <= 2``; RK4 is unstable beyond 2.78), else the run
    would measure the integrator, not the loop: a ParameterError says which step would do.
    """
    import control

    if order < 1:
        raise ParameterError(f"pade_order must be >= 1, got {order}")
    num, den = control.pade(delay, order)
    pade = from_zpk(np.roots(num), np.roots(den), num[0] / den[0])
    pa, pb, pc, pd = plant_matrices(pade)
    fastest = float(np.max(np.abs(np.linalg.eigvals(pa))))
    if dt * fastest > 2.0:
        raise ParameterError(f"the order-{order} Pade approximant of the delay {delay:g} has a "
                             f"pole at |s| = {fastest:.4g}; RK4 needs dt <= {2.0 / fastest:.4g} "
                             f"(got {dt:g}): lower pade_order or the step")  # fmt: skip
    n, q = a.shape[0], pa.shape[0]
    a_aug = np.zeros((n + q, n + q))
    a_aug[:n, :n], a_aug[:n, n:], a_aug[n:, n:] = a, np.outer(b, pc), pa
    b_aug = np.concatenate([b * pd, pb])
    c_aug = np.concatenate([c, d * pc])
    return a_aug, b_aug, c_aug, d * pd, np.concatenate([xp0, np.zeros(q)])


def _solve_output(
    law_of_y: Callable[[float], float], c0: float, d: float, u_guess: float, tol: float, maxit: int
) -> float | None:
    """Solve y = c0 + d * law(y); mirror of the harness's dg_output (same iterates).

    One fixed-point step y1 = c0 + d law(y0) from y0 = c0 + d u_guess, then secant steps on the
    residual g(y) = y - c0 - d law(y), which are exact after one step when the law is affine in
    y and converge superlinearly otherwise; plain fixed-point iteration would need
    |d dlaw/dy| < 1, which a high-gain law rarely satisfies.  None when it does not converge.
    """
    y0 = c0 + d * u_guess
    du = d * law_of_y(y0)
    g0 = y0 - c0 - du
    if abs(g0) <= tol * (abs(y0) + abs(c0) + abs(du)):
        return y0
    y1 = y0 - g0
    for _ in range(maxit):
        du = d * law_of_y(y1)
        g1 = y1 - c0 - du
        if not np.isfinite(g1):
            return None
        if abs(g1) <= tol * (abs(y1) + abs(c0) + abs(du)):
            return y1
        if g1 == g0:
            return None
        y0, g0, y1 = y1, g1, y1 - g1 * (y1 - y0) / (g1 - g0)
    return None


# -- the Python engine (mirror of the C harness) ------------------------------------------------


def _run_python(ctl: Controller, spec: HarnessInput) -> HarnessRun:
    """Run ``spec`` by calling the controller's methods; same semantics as the C harness."""
    s = ctl.shape
    dtype = np.dtype(getattr(ctl, "dtype", np.float64))
    tol = 64.0 * float(np.finfo(dtype).eps)
    P = np.asarray(spec.P, dtype=dtype)
    x = np.array(spec.x0, dtype=dtype)
    xp = np.array(spec.xp0, dtype=float).reshape(-1)
    a, b, c, d = spec.a, spec.b, spec.c, float(spec.d)
    th = s.state_slices["theta_hat"]
    i_u = s.state_slices["u_chain"].start if s.k else -1
    yr = np.asarray(spec.yr, dtype=dtype)
    q = np.asarray(spec.q, dtype=dtype) if s.nq else None
    w = np.asarray(spec.w, dtype=float)
    lim, rec = spec.max_abs, max(int(spec.record_every), 1)
    tmin, tmax = P[s.param_slices["theta_min"]], P[s.param_slices["theta_max"]]
    out: dict[str, list] = {"y": [], "u": [], "z": [], "th": [], "x": []}

    def state_ok(x: np.ndarray, xp: np.ndarray) -> bool:
        return bool(np.all(np.isfinite(x)) and np.all(np.isfinite(xp)))

    def value_ok(v: float) -> bool:
        return bool(np.isfinite(v) and abs(v) <= lim)

    def record(y: float, u: float, z: np.ndarray, x: np.ndarray) -> None:
        out["y"].append(y)
        out["u"].append(u)
        out["z"].append(np.array(z, dtype=float))
        out["th"].append(np.array(x[th], dtype=float))
        if spec.record_x:
            out["x"].append(np.array(x, dtype=float))

    def accepted(j: int, y: float, u: float, z: np.ndarray, x: np.ndarray) -> bool:
        """Check y and u of step j and record them (every ``rec``-th step); False: diverged."""
        if not (value_ok(y) and value_ok(u)):
            return False
        if j % rec == 0:
            record(y, u, z, x)
        return True

    def q_at(i: int) -> np.ndarray | None:
        return None if q is None else q[:, i]

    status, j, fits = STATUS_OK, 0, 0
    ident = spec.identifier
    samples: list[float] = []  # the identifier's record: y at the samples, u at every step
    inputs: list[float] = []
    phi = None if ident is None else ident.start
    if spec.mode == "sampled":
        u_prev, y_s, j_s = spec.u_prev, 0.0, 0
        for j in range(spec.steps + 1):
            if not state_ok(x, xp):
                status = STATUS_DIVERGED
                break
            y = float(c @ xp + d * u_prev + w[j])
            if j % spec.hold == 0:  # the sample: what the controller reads until the next
                y_s, j_s = y, j
                if ident is not None:
                    samples.append(y)
                    if is_due(j // spec.hold, ident.first, ident.last, ident.every,
                              ident.least):  # fmt: skip
                        _, phi, theta, _ = ident.fit(ident.constants, samples, inputs,
                                                     spec.hold, ident.iterations, phi)  # fmt: skip
                        if theta is not None:
                            x = x.copy()
                            x[th.start:th.start + theta.size] = theta
                            fits += 1
            _, u, z = ctl.rhs(x, y_s, yr[:, j_s], q_at(j_s), P)
            x_next = x
            if j < spec.steps:
                x_next, u = ctl.step(x, y_s, yr[:, j_s], q_at(j_s), P, spec.dt,
                                     method=spec.method)  # fmt: skip
            u = float(u)
            inputs.append(u)
            if not accepted(j, y, u, z, x):
                status = STATUS_DIVERGED
                break
            if j == spec.steps:
                break
            x = np.asarray(x_next, dtype=dtype)
            xp = a @ xp + b * u
            u_prev = u
    else:
        h, h2, h6 = spec.dt, 0.5 * spec.dt, spec.dt / 6.0
        ug = [spec.u_prev]

        def deriv(x: np.ndarray, xp: np.ndarray, i: int):
            c0 = float(c @ xp + w[i])
            if i_u >= 0:
                y = c0 + d * float(x[i_u])
            elif d == 0.0:
                y = c0
            else:
                y_solved = _solve_output(
                    lambda yy: float(ctl.law(x, yy, yr[:, i], q_at(i), P)),
                    c0, d, ug[0], tol, spec.maxit,
                )  # fmt: skip
                if y_solved is None:
                    return None
                y = y_solved
            xdot, u, z = ctl.rhs(x, y, yr[:, i], q_at(i), P)
            u = float(u)
            ug[0] = u
            return np.asarray(xdot, dtype=dtype), a @ xp + b * u, y, u, z

        for j in range(spec.steps + 1):
            if not state_ok(x, xp):
                status = STATUS_DIVERGED
                break
            r1 = deriv(x, xp, 2 * j)
            if r1 is None:
                status = STATUS_LOOP
                break
            k1, p1, y, u, z = r1
            if not accepted(j, y, u, z, x):
                status = STATUS_DIVERGED
                break
            if j == spec.steps:
                break
            r2 = deriv(x + h2 * k1, xp + h2 * p1, 2 * j + 1)
            r3 = r2 and deriv(x + h2 * r2[0], xp + h2 * r2[1], 2 * j + 1)
            r4 = r3 and deriv(x + h * r3[0], xp + h * r3[1], 2 * j + 2)
            if r4 is None:
                status = STATUS_LOOP
                break
            (k2, p2, *_), (k3, p3, *_), (k4, p4, *_) = r2, r3, r4
            x = x + h6 * (k1 + 2 * k2 + 2 * k3 + k4)
            xp = xp + h6 * (p1 + 2 * p2 + 2 * p3 + p4)
            x[th] = np.clip(x[th], tmin, tmax)
            ug[0] = u

    def stack(key: str, rows: int) -> np.ndarray:
        return np.array(out[key], dtype=float).reshape(-1, rows).T

    return HarnessRun(
        status=status,
        fail_step=j,
        y=np.array(out["y"], dtype=float),
        u=np.array(out["u"], dtype=float),
        z=stack("z", s.nsteps),
        theta_hat=stack("th", s.ntheta),
        x=stack("x", s.nx) if spec.record_x else None,
        x_final=x,
        xp_final=xp,
        fits=fits,
    )


# -- the entry point ----------------------------------------------------------------------------


def simulate(
    sys: Any,
    controller: Controller,
    P: ArrayLike,
    t_final: float,
    dt: float,
    *,
    mode: str = "sampled",
    reference: Signal | None = None,
    disturbance: Signal | None = None,
    output_disturbance: Signal | None = None,
    x0: ArrayLike | None = None,
    xp0: ArrayLike | None = None,
    u_prev: float = 0.0,
    record_every: int = 1,
    record_x: bool = False,
    max_abs: float = 1e12,
    maxit: int = 50,
    engine: str = "auto",
    delay: float = 0.0,
    pade_order: int = 3,
    step_method: str = DEFAULT_METHOD,
    multirate: int = 1,
    identifier: IdentifierRun | None = None,
) -> SimulationResult:
    r"""Simulate the closed loop of a SISO plant and a generated controller.

    .. math::

        \dot x_p = A x_p + B u, \qquad y = C x_p + D u + w(t)

    with the controller seeing y, ``y_r(t)`` (NYR derivatives) and ``q(t)``.

    Parameters
    ----------
    sys
        The plant: a continuous-time SISO python-control StateSpace or (proper)
        TransferFunction.  Biproper plants (D != 0) are allowed.
    controller
        A :class:`~darcgen.simulation.controllers.Controller` (a NumpyController or a
        CController, e.g. from :func:`darcgen.pipeline.build_controller`).
    P
        Flat parameter vector (contract.md layout, length NP).
    t_final, dt
        Horizon, and the RK4 step (continuous) or sampling period Ts (sampled).  The horizon is
        rounded to a whole number of steps.
    mode
        ``"continuous"``: plant and controller integrated jointly by classical RK4 at dt,
        theta_hat clamped into its box after each step.  For k >= 1 the plant input u is the
        controller state u-chain[0], so y is explicit even when D != 0.  For k = 0 and D != 0,
        ``y = C x_p + D law(y) + w`` is an algebraic loop, solved at every RK4 stage by one
        fixed-point step followed by secant steps (exact in one step when the law is affine in
        y); if it does not converge within ``maxit`` iterations (no or no unique solution) the
        run stops with ``stable=False`` and ``message`` saying so.  Signals are evaluated at the
        RK4 stage times.

        ``"sampled"`` (default): the plant is discretised exactly with a zero-order hold at Ts
        and the controller advanced by its ``step``.  At ``t_j = j Ts`` the measurement is
        ``y_j = C x_j + D u_{j-1} + w(t_j)``: a sampler reads the output just before the new
        input is applied, so the feedthrough carries the input held over the previous interval
        (``u_{-1} = u_prev``) and no algebraic loop exists; ``u_j`` is computed from
        ``(x_j, y_j, y_r(t_j), q(t_j))`` and held over ``[t_j, t_{j+1})``.
    reference
        ``t -> y_r, y_r', ..., y_r^(N)`` (NYR values); default zero.  Signals are first called
        with the whole time array (return shape (NYR, len(t))) and per point if that fails.
    disturbance
        ``t -> q(t)`` (NQ values), the disturbance basis the controller is told about.
    output_disturbance
        ``t -> w(t)``, added to the measured output (e.g. runout).
    x0
        Controller state at t = 0; default zero with theta_hat at the centre of its box.
        For k >= 1 the u-chain is then set by ``init_chain`` at t = 0 (in continuous mode with
        D != 0, together with y(0) = C x_p(0) + D u(0) + w(0), by the loop solver).
    xp0
        Plant state at t = 0; default zero.
    u_prev
        Sampled mode: the input held before t = 0; continuous mode: first guess of the loop.
    record_every, record_x
        Keep every ``record_every``-th point; keep the controller state trace too.
    max_abs
        Divergence threshold on |y| and |u|.  States are only required to stay finite: their
        sizes depend on the plant realization and the units (u-chain derivatives scale with
        bandwidth^j), and the K-filter states are bounded whenever y and u are.  NaN or inf
        anywhere counts as divergence.
    maxit
        Iteration limit of the algebraic-loop solver.
    engine
        ``"auto"``: the C harness when the controller has it, else the Python loop; ``"c"``
        requires the harness; ``"python"`` always loops in Python (slow, for cross-checks).
    delay
        Input delay: the plant sees ``u(t - delay)``.  Sampled mode: exact (a shift register
        of past inputs and the modified ZOH of the fractional part; ``y_j`` carries the input
        the plant holds just before ``t_j`` through D).  Continuous mode: the plant behind a
        Pade approximant of order ``pade_order`` (method.md section 13).  ``xp_final`` of the
        result then holds the plant state followed by the register (sampled) or the
        approximant's states (continuous).
    pade_order
        Order of the continuous-mode Pade approximant.
    step_method
        Sampled mode: the controller's step, ``"rk4"`` or ``"exact"`` (method.md section 11).
    multirate
        Sampled mode: M >= 1 input updates per sample (method.md section 13.3). The controller
        steps at Ts / M and the plant holds each input for Ts / M; y, y_r and q are read at
        the sample instants j Ts only and held over the M steps. The result is recorded at
        every update instant (its ``dt`` is Ts / M), its ``y`` the output there, so the
        metrics see the output between the samples too.
    identifier
        Sampled mode: the output-error identifier (method.md §23): at the samples it is due
        it fits the samples and inputs so far, and a fit it uses replaces theta_hat's -a and
        b. The C harness runs it when the controller was built with it
        (``CController.has_identifier``), else the Python loop.

    Returns
    -------
    SimulationResult
        ``stable=False`` and ``diverged_at`` when the run stopped early; never raises for that.

    Raises
    ------
    ParameterError
        Invalid plant, sizes, mode, engine or step, or a non-finite entry of P (the sign
        rules of :func:`darcgen.certificates.validate` are the case loader's and
        ``<name>_check_params``'s; a test may run a P that breaks them on purpose).

    Examples
    --------
    >>> ctl = load_controller(numpy_module=mod, c_sources=sources)  # doctest: +SKIP
    >>> res = simulate(plant, ctl, P, 0.02, 25e-6, reference=smart_seek)  # doctest: +SKIP
    >>> res.stable, abs(res.e).max()  # doctest: +SKIP
    """
    if mode not in MODES:
        raise ParameterError(f"mode must be one of {MODES}, got {mode!r}")
    if engine not in ENGINES:
        raise ParameterError(f"engine must be one of {ENGINES}, got {engine!r}")
    check_method(step_method)
    if not isinstance(controller, Controller):
        raise ParameterError(f"{type(controller).__name__} does not implement the Controller API")
    if not (np.isfinite(dt) and dt > 0 and np.isfinite(t_final) and t_final >= 0):
        raise ParameterError(f"need dt > 0 and t_final >= 0, got dt = {dt}, t_final = {t_final}")
    if int(record_every) < 1:
        raise ParameterError(f"record_every must be >= 1, got {record_every}")
    if not (np.isfinite(delay) and delay >= 0):
        raise ParameterError(f"need delay >= 0, got {delay}")
    if not (isinstance(multirate, (int, np.integer)) and multirate >= 1):
        raise ParameterError(f"multirate must be an integer >= 1, got {multirate!r}")
    if multirate > 1 and mode != "sampled":
        raise ParameterError("multirate > 1 needs mode='sampled': a continuous run has no "
                             "samples to hold")  # fmt: skip
    if identifier is not None and mode != "sampled":
        raise ParameterError("an identifier needs mode='sampled': it fits the samples")
    dt = dt / int(multirate)  # the controller's step and the plant's hold
    s = controller.shape
    a, b, c, d = plant_matrices(sys)
    n = a.shape[0]
    if t_final / dt > MAX_STEPS:
        raise ParameterError(f"t_final / dt = {t_final / dt:.3g} steps; at most MAX_STEPS = "
                             f"{MAX_STEPS:.0e}")  # fmt: skip
    steps = int(round(t_final / dt))

    P = vector(P, "P")
    if P.shape != (s.np,):
        raise ParameterError(f"P has {P.size} entries; shape {s.tag} needs NP = {s.np}")
    if not np.all(np.isfinite(P)):  # the caller's error, not a run that diverged
        bad = [name for name, sl in s.param_slices.items() if not np.all(np.isfinite(P[sl]))]
        raise ParameterError(f"P has a non-finite entry in {', '.join(bad)}; every parameter "
                             "must be a finite number")  # fmt: skip
    th = s.state_slices["theta_hat"]
    if x0 is None:
        psl = s.param_slices
        x0 = np.zeros(s.nx)
        x0[th] = 0.5 * (P[psl["theta_min"]] + P[psl["theta_max"]])
    x_start: np.ndarray = vector(x0, "x0")
    if x_start.shape != (s.nx,):
        raise ParameterError(f"x0 has {x_start.size} entries; shape {s.tag} needs NX = {s.nx}")
    xp0 = np.zeros(n) if xp0 is None else vector(xp0, "xp0")
    if xp0.shape != (n,):
        raise ParameterError(f"xp0 has {xp0.size} entries; the plant has order {n}")
    if mode == "sampled":
        a, b, c, d, xp0 = sampled_plant(a, b, c, d, dt, delay, xp0, u_prev)
    elif delay:
        a, b, c, d, xp0 = pade_plant(a, b, c, d, delay, pade_order, dt, xp0)

    grid = np.arange(steps + 1) * dt if mode == "sampled" else np.arange(2 * steps + 1) * dt / 2
    yr = sample(reference, grid, s.nyr, "reference")
    q = sample(disturbance, grid, s.nq, "disturbance")
    w = sample(output_disturbance, grid, None, "output_disturbance")

    use_c = isinstance(controller, CController) and controller.has_harness and (
        identifier is None or controller.has_identifier)
    if engine == "c" and not use_c:
        raise ParameterError("engine='c' needs a CController compiled with the harness (and, "
                             "with an identifier, with it)")  # fmt: skip
    if engine == "python":
        use_c = False
    tag = "c" if use_c else "python"

    # t = 0: initialise the u-chain (k >= 1) at the initial measurement.
    q0 = q[:, 0] if s.nq else None
    status = STATUS_OK
    if s.k:
        c0 = float(c @ xp0 + w[0])
        if mode == "sampled" or d == 0.0:
            y_start = c0 + d * u_prev
            x_start = np.asarray(controller.init_chain(x_start, y_start, yr[:, 0], q0, P), float)
        else:
            i_u = s.state_slices["u_chain"].start
            dtype = np.dtype(getattr(controller, "dtype", np.float64))
            y0 = _solve_output(
                lambda y: float(controller.init_chain(x_start, y, yr[:, 0], q0, P)[i_u]),
                c0, d, u_prev, 64.0 * float(np.finfo(dtype).eps), maxit,
            )  # fmt: skip
            if y0 is None:
                status = STATUS_LOOP
            else:
                x_start = np.asarray(controller.init_chain(x_start, y0, yr[:, 0], q0, P), float)

    spec = HarnessInput(
        mode=mode, P=P, x0=x_start, xp0=xp0, a=a, b=b, c=c, d=d, dt=float(dt), steps=steps,
        yr=yr, q=q, w=w, u_prev=float(u_prev), max_abs=float(max_abs),
        record_every=int(record_every), record_x=bool(record_x), maxit=int(maxit),
        method=step_method, hold=int(multirate), identifier=identifier,
    )  # fmt: skip
    if status != STATUS_OK:
        run = HarnessRun(status, 0, np.zeros(0), np.zeros(0), np.zeros((s.nsteps, 0)),
                         np.zeros((s.ntheta, 0)), np.zeros((s.nx, 0)) if record_x else None,
                         x_start, xp0)  # fmt: skip
    elif use_c:
        assert isinstance(controller, CController)
        run = controller.run_harness(spec)
    else:
        with np.errstate(over="ignore", invalid="ignore"):  # divergence is detected, not warned
            run = _run_python(controller, spec)
    return _result(run, spec, yr, tag)


def _result(run: HarnessRun, spec: HarnessInput, yr: np.ndarray, engine: str) -> SimulationResult:
    rec = max(spec.record_every, 1)
    k = run.y.size
    idx = np.arange(0, spec.steps + 1, rec)[:k]
    time = idx * spec.dt
    stride = 1 if spec.mode == "sampled" else 2
    yr0 = np.asarray(yr[0, idx * stride], dtype=float)
    e = run.y - yr0
    ok = run.status == STATUS_OK
    judged: Verdict = (envelope_verdict(time, {"e": e, "u": run.u}) if ok
                       else stopped_verdict("diverged" if run.status == STATUS_DIVERGED
                                            else "loop", run.message))  # fmt: skip
    return SimulationResult(
        time=time,
        y=run.y,
        u=run.u,
        yr=yr0,
        e=e,
        z=run.z,
        theta_hat=run.theta_hat,
        x=run.x,
        stable=judged.stable,
        diverged_at=None if ok else run.fail_step * spec.dt,
        mode=spec.mode,
        dt=spec.dt,
        engine=engine,
        message=f"growing: {judged.detail}" if judged.verdict == "growing" else run.message,
        verdict=judged.verdict,
        criterion=judged.criterion,
        growth_rate=judged.growth_rate,
        x_final=run.x_final,
        xp_final=run.xp_final,
        fits=run.fits,
    )

"""The case's loop linearized at rest: how far from instability it is on one plant.

A tuned D-ARC with small Gamma and no robust terms is nearly linear, so the linearized loop
says what a simulation of a finite horizon cannot: a mode growing too slowly to show in the
envelope over 20 ms (method.md section 19) is still a spectral radius above 1. It is
``darcgen tune``'s screen (on the nominal truth and on ``[tune].screen`` family members) and a
column of ``darcgen montecarlo`` (every member). Frozen at the start, it cannot see where
adaptation may take theta_hat: :func:`box_ends` freezes each adapted estimate at each end of
its projection box in turn (``darcgen montecarlo --box-ends``, method.md section 22.6).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..analysis.tune import jacobian
from ..simulation import Controller
from ..simulation.engine import pade_plant, plant_matrices, sampled_plant
from .model import Model

if TYPE_CHECKING:
    import control

__all__ = ["box_ends", "instability"]

Array = NDArray[np.float64]


def instability(model: Model, ctl: Controller, P: Array, plant: control.StateSpace | None = None,
                decay: float = 0.0, theta_hat: Array | None = None) -> float | None:  # fmt: skip
    """Distance from instability of the case's loop on ``plant`` (default the nominal truth),
    linearized at rest with adaptation frozen, or from a decay rate ``decay`` of its slowest
    mode.

    Parameters
    ----------
    model : Model
        The case (mode, Ts, input delay, x0, shape).
    ctl : Controller
        The emitted controller; its ``step`` (sampled) or ``rhs`` (continuous) is differentiated.
    P : ndarray
        Parameters; Gamma is zeroed, so theta_hat's states (constant) are left out.
    plant : control.StateSpace, optional
        Truth plant in internal units.
    decay : float
        sigma >= 0, per internal time unit: the distance is to modes that decay as e^{-sigma t}.
    theta_hat : ndarray, optional
        Where the estimate is frozen (default the case's start, ``model.x0()``).

    Returns
    -------
    float or None
        Sampled mode: spectral radius - e^{-sigma Ts} of one period (the ZOH plant, its input
        delay included, and one step of the controller by the case's step_method; with
        [simulation].multirate M, M steps at Ts / M on the y of the sample), continuous
        mode: the largest real part of the loop's eigenvalues + sigma (an input delay behind
        the run's Pade approximant of [simulation].pade_order); < 0: every mode decays
        faster. None for a biproper k = 0 loop in continuous time, whose algebraic loop at rest
        is left to the simulation.
    """
    s, sim = model.shape, model.simulation()
    P = P.copy()
    P[s.param_slices["gamma"]] = 0.0
    a, b, c, d = plant_matrices(model.truth if plant is None else plant)
    delay = model.delay + sim.compute_delay  # the plant the loop runs, its input delay included
    if sim.mode == "sampled":
        a, b, c, d, _ = sampled_plant(a, b, c, d, sim.update, delay, np.zeros(a.shape[0]), 0.0)
    elif delay:  # behind the run's Pade approximant
        a, b, c, d, _ = pade_plant(a, b, c, d, delay, sim.pade_order, sim.dt, np.zeros(a.shape[0]))
    x0, th = model.x0(), s.state_slices["theta_hat"]
    if theta_hat is not None:
        x0[th] = theta_hat
    free = np.setdiff1d(np.arange(s.nx), np.arange(s.nx)[th])
    yr, q = np.zeros(s.nyr), (np.zeros(s.nq) if s.nq else None)
    nxp = a.shape[0]

    def state(w: Array) -> Array:
        x = x0.copy()
        x[free] = w[nxp:nxp + free.size]
        return x

    if sim.mode == "sampled":

        def period(w: Array) -> Array:
            """One sample: y read once, then ``multirate`` steps of controller and plant."""
            xp, x, u = w[:nxp], state(w), w[-1]
            y = float(c @ xp + d * u)
            for _ in range(sim.multirate):
                x, u = ctl.step(x, y, yr, q, P, sim.update, method=sim.step_method)
                x, u = np.asarray(x), float(u)
                xp = a @ xp + b * u
            return np.concatenate([xp, x[free], [u]])

        J = jacobian(period, np.zeros(nxp + free.size + 1))  # noqa: N806
        return float(np.max(np.abs(np.linalg.eigvals(J)))) - math.exp(-decay * sim.ts)
    if s.k == 0 and d != 0.0:
        return None
    i_u = s.state_slices["u_chain"].start if s.k else -1

    def flow(w: Array) -> Array:
        xp, x = w[:nxp], state(w)
        y = float(c @ xp + (d * x[i_u] if i_u >= 0 else 0.0))
        xdot, u, _ = ctl.rhs(x, y, yr, q, P)
        u = float(x[i_u]) if i_u >= 0 else float(u)
        return np.concatenate([a @ xp + b * u, np.asarray(xdot)[free]])

    J = jacobian(flow, np.zeros(nxp + free.size))  # noqa: N806
    return float(np.max(np.linalg.eigvals(J).real)) + decay


def box_ends(model: Model, ctl: Controller, P: Array,
             plant: control.StateSpace | None = None) -> tuple[float, str] | None:  # fmt: skip
    """The least stable of the loops with one adapted estimate frozen at an end of its box.

    Projection keeps theta_hat in its box, not the loop stable: a disturbance that excites the
    regressors can drift an estimate to where the frozen loop is unstable (the VCM's b_2 at the
    low end, method.md section 22.6). Each entry with a nonzero Gamma is set to its theta_min
    and to its theta_max, the others at the start, and the loop linearized there.

    Returns
    -------
    (distance, where) or None
        The largest :func:`instability` over those loops and which it is (e.g. ``"b_2 low"``);
        None when no entry is adapted or the loop is not judged (:func:`instability`'s None).
    """
    s = model.shape
    sl, start = s.param_slices, model.x0()[s.state_slices["theta_hat"]]
    ends = {"low": P[sl["theta_min"]], "high": P[sl["theta_max"]]}
    worst: tuple[float, str] | None = None
    for j, name in enumerate(s.theta_names()):
        if P[sl["gamma"]][j] == 0.0:
            continue
        for end, bound in ends.items():
            theta_hat = start.copy()
            theta_hat[j] = bound[j]
            d = instability(model, ctl, P, plant, theta_hat=theta_hat)
            if d is None:
                return None
            if worst is None or d > worst[0]:
                worst = (d, f"{name} {end}")
    return worst

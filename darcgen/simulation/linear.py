"""Sampled-data loop of a linear discrete controller (a classical design) and a linear plant.

The D-ARC engine drives emitted code; a classical controller is four matrices, so its loop is
stepped here in NumPy with the timing of the D-ARC sampled loop (the plant held by a ZOH at Ts,
``y_j = C x_j + D u_{j-1} + w(t_j)`` read just before ``u_j`` is applied), so the two designs
are compared on the same footing. A reference feedforward u_ff (its samples) is added to the
controller's output, u_j = C_c x_c + D_c e_j + u_ff,j. The loop is linear, so its stability is
exact (the feedforward does not enter it): the spectral radius of :func:`closed_loop_matrix`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ParameterError
from .engine import SimulationResult, plant_matrices, sampled_plant
from .signals import Signal, sample
from .verdict import envelope_verdict, stopped_verdict

__all__ = ["closed_loop_matrix", "simulate_linear"]

Array = NDArray[np.float64]
Matrices = tuple[Array, Array, Array, Array]


def _discrete(sys: Any, ts: float, delay: float) -> tuple[Array, Array, Array, float]:
    """The ZOH plant at ``ts`` with its input delay (exact: engine.sampled_plant)."""
    a, b, c, d = plant_matrices(sys)
    ad, bd, c, d, _ = sampled_plant(a, b, c, d, ts, delay, np.zeros(a.shape[0]), 0.0)
    return np.asarray(ad), np.asarray(bd), c, d


def _loop(sys: Any, controller: Matrices, ts: float,
          delay: float = 0.0) -> tuple[Array, Array, Array, Array, Array]:  # fmt: skip
    """The loop as one discrete system, state (x_p, x_c, u_{j-1}), inputs (y_r, w) and u_ff:
    its state map, the input maps of y_r - w and of u_ff, and the rows giving y_j and u_j
    (y = Y s + w; u = U s + D_c (y_r - w) + u_ff)."""
    ap, bp, cp, dp = _discrete(sys, ts, delay)
    ac, b_c, c_c, d_c = (np.atleast_2d(np.asarray(m, dtype=float)) for m in controller)
    n, m = ap.shape[0], ac.shape[0]
    bc, cc, dc = b_c.reshape(m), c_c.reshape(m), float(d_c.reshape(()))
    y_row = np.concatenate([cp, np.zeros(m), [dp]])
    u_row = np.concatenate([np.zeros(n), cc, [0.0]]) - dc * y_row
    top = np.hstack([ap, np.zeros((n, m + 1))]) + np.outer(bp, u_row)
    mid = np.hstack([np.zeros((m, n)), ac, np.zeros((m, 1))]) - np.outer(bc, y_row)
    state = np.vstack([top, mid, u_row])
    # e = y_r - Y s - w and u = U s + dc (y_r - w): both inputs enter as (y_r - w)
    feed = np.concatenate([bp * dc, bc, [dc]])
    push = np.concatenate([bp, np.zeros(m), [1.0]])  # u_ff enters where u does
    return state, feed, push, y_row, u_row


def closed_loop_matrix(sys: Any, controller: Matrices, ts: float, delay: float = 0.0) -> Array:
    """The loop's state map with no reference or disturbance, state (x_p, x_c, u_{j-1}):
    ``e_j = -y_j``, ``u_j = C_c x_c + D_c e_j``, ``x_c' = A_c x_c + B_c e_j``."""
    return _loop(sys, controller, ts, delay)[0]


def simulate_linear(sys: Any, controller: Matrices, t_final: float, ts: float, *,
                    reference: Signal | None = None, output_disturbance: Signal | None = None,
                    delay: float = 0.0, feedforward: Array | None = None,
                    max_abs: float = 1e12) -> SimulationResult:  # fmt: skip
    """The sampled loop of ``controller`` = (A_c, B_c, C_c, D_c) (discrete, on e = y_r - y)
    and the plant ``sys``, from rest; a :class:`SimulationResult` without D-ARC's z and
    theta_hat traces.

    Parameters
    ----------
    sys
        Continuous-time SISO plant (discretized exactly with a ZOH at ``ts``).
    controller
        Discrete state-space matrices at ``ts``.
    t_final, ts
        Horizon and sampling period.
    reference, output_disturbance
        ``t -> y_r`` (its first row is used) and ``t -> w(t)`` added to the measured output.
    delay
        Input delay of the plant (exact, as in the D-ARC's sampled runs).
    feedforward
        u_ff at the sample instants j ts, j = 0 .. round(t_final / ts), added to u_j (None:
        none).
    max_abs
        Divergence threshold on |y| and |u|.
    """
    state, feed, push, y_row, u_row = _loop(sys, controller, ts, delay)
    dc = float(feed[-1])
    steps = int(round(t_final / ts))
    grid = np.arange(steps + 1) * ts
    yr = sample(reference, grid, 1, "reference")[0] if reference is not None else 0.0 * grid
    w = sample(output_disturbance, grid, None, "output_disturbance")
    drive = yr - w
    uff = np.zeros(steps + 1) if feedforward is None else np.asarray(feedforward, dtype=float)
    if uff.shape != grid.shape:
        raise ParameterError(f"feedforward needs one value per sample, {grid.size}; got "
                             f"shape {uff.shape}")  # fmt: skip
    inputs = np.outer(drive, feed) + np.outer(uff, push)
    trace = np.zeros((steps + 1, state.shape[0]))
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(steps):  # in place: two operations a sample
            np.matmul(state, trace[j], out=trace[j + 1])
            trace[j + 1] += inputs[j]
        ys = trace @ y_row + w
        us = trace @ u_row + dc * drive + uff
    bad = np.flatnonzero(~((np.abs(ys) <= max_abs) & (np.abs(us) <= max_abs)))  # NaN too
    done = int(bad[0]) if bad.size else steps + 1
    time = grid[:done]
    y_out, u_out = ys[:done], us[:done]
    e_out = y_out - yr[:done]
    completed = done == steps + 1
    judged = (envelope_verdict(time, {"e": e_out, "u": u_out}) if completed
              else stopped_verdict("diverged", "diverged"))  # fmt: skip
    return SimulationResult(
        time=time, y=y_out, u=u_out, yr=np.asarray(yr[:done], dtype=float), e=e_out,
        z=np.zeros((0, done)), theta_hat=np.zeros((0, done)), x=None, stable=judged.stable,
        diverged_at=None if completed else done * ts, mode="sampled", dt=ts, engine="python",
        message="completed" if completed else "diverged",
        verdict=judged.verdict, criterion=judged.criterion, growth_rate=judged.growth_rate,
        x_final=None, xp_final=None,
    )  # fmt: skip

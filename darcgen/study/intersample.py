"""The tracking error between the samples of a sampled-data run (method.md section 13.2).

The sampled loop's metrics are taken at the sample instants, where the controller looks; the
plant moves in between. For a linear plant driven by the held (and possibly delayed) input the
loop produced, the exact zero-order-hold response at a step Ts / M gives the error at M points
per sample, so no lightly damped resonance can hide between two samples unseen. The same
discrete plant as the loop's (:func:`darcgen.simulation.engine.sampled_plant`, delay included)
runs at the finer step, so at M = 1 the result is the sampled run's own max |e|.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..exceptions import ParameterError
from ..simulation.engine import plant_matrices, sampled_plant
from ..simulation.signals import Signal, sample

if TYPE_CHECKING:
    import control

__all__ = ["intersample_error"]


def intersample_error(
    plant: control.StateSpace,
    u: ArrayLike,
    ts: float,
    points: int,
    *,
    reference: Signal,
    output_disturbance: Signal | None = None,
    delay: float = 0.0,
    u_prev: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The error ``e = y - y_r`` of a sampled run at ``points`` instants per sample.

    Parameters
    ----------
    plant : control.StateSpace
        The continuous-time truth plant, at rest at t = 0 (as the loop ran it).
    u : array_like
        The loop's inputs u_0, u_1, ...: u_j is held over ``[t_j, t_j + Ts)``; the last one is
        not applied within the horizon (``SimulationResult.u``).
    ts : float
        Sampling period of the run.
    points : int
        Evaluation instants per sample (>= 1): ``t = j Ts + i Ts / points``.
    reference, output_disturbance : Signal
        ``t -> y_r`` (one row: ``Scenario.reference(1)``) and ``t -> w(t)``, as in the loop.
    delay : float
        The run's input delay (exact here as in the loop).
    u_prev : float
        The input held before t = 0.

    Returns
    -------
    time, e : ndarray
        The instants (the sample instants among them, every ``points``-th) and the error there,
        each measured as the sampler would read it: just before a switch of the input.

    Raises
    ------
    ParameterError
        ``points`` < 1 or no input.
    """
    if isinstance(points, bool) or not isinstance(points, int) or points < 1:
        raise ParameterError(f"points per sample must be an integer >= 1, got {points!r}")
    u = np.asarray(u, dtype=float).reshape(-1)
    if u.size < 1:
        raise ParameterError("need at least one input u_0")
    a, b, c, d = plant_matrices(plant)
    h = ts / points
    ad, bd, c_aug, d_aug, x = sampled_plant(a, b, c, d, h, delay, np.zeros(a.shape[0]), u_prev)
    fine = np.repeat(u[:-1], points)  # the input over each fine step
    held = np.concatenate([[u_prev], fine])  # the input held just before each instant
    y = np.empty(fine.size + 1)
    for i, u_i in enumerate(fine):
        y[i] = c_aug @ x + d_aug * held[i]
        x = ad @ x + bd * u_i
    y[-1] = c_aug @ x + d_aug * held[-1]
    time = np.arange(y.size) * h
    w = sample(output_disturbance, time, None, "output_disturbance")
    return time, y + w - sample(reference, time, 1, "reference")[0]

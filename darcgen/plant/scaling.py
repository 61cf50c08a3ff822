"""Units of a plant: the same system with time, output or input measured in other units.

Polynomial coefficients are only formed for models that the caller has brought into well-scaled
units (method.md section 7); these functions are how they get there.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ..exceptions import ParameterError
from .realize import _finite_nonzero, as_statespace

if TYPE_CHECKING:
    import control

__all__ = ["scale_input", "scale_output", "scale_time"]


def _same_type(sys: Any, like: control.StateSpace, a: Any, b: Any, c: Any, d: Any) -> Any:
    """The plant (a, b, c, d) as the type of ``sys``, keeping the signal names of ``like``."""
    import control

    out = control.ss(
        a,
        b,
        c,
        d,
        inputs=like.input_labels,
        outputs=like.output_labels,
        states=like.state_labels,
    )
    if isinstance(sys, control.TransferFunction):
        return control.tf(out)
    return out


def scale_time(sys: Any, time_unit_s: float) -> Any:
    """The same plant with time measured in units of ``time_unit_s`` seconds.

    With ``tau = t / T`` (``T = time_unit_s``), ``dx/dtau = T dx/dt``, so
    ``A -> T A``, ``B -> T B`` and ``C``, ``D`` are unchanged. The state keeps its meaning and
    the new transfer function is ``G_new(s') = G(s' / T)``: its response at ``w' = w T`` rad
    per time unit equals the original's at ``w`` rad/s. Exact (two scalings by ``T``).

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time model with time in seconds.
    time_unit_s : float
        Length of the new time unit in seconds, > 0 (``1e-3`` for milliseconds).

    Returns
    -------
    control.StateSpace or control.TransferFunction
        Same type as ``sys`` (a TransferFunction goes through its state-space form).

    Raises
    ------
    ParameterError
        If ``time_unit_s`` is not a finite positive number, or ``sys`` is not a continuous
        model.

    Examples
    --------
    >>> g = control.ss([[-1000.0]], [[1000.0]], [[1.0]], [[0.0]])   # 1 / (1e-3 s + 1)
    >>> scale_time(g, 1e-3).A                                         # 1 / (s' + 1), s' in 1/ms
    array([[-1.]])
    """
    t = _finite_nonzero(time_unit_s, "time_unit_s")
    if t < 0:
        raise ParameterError(f"time_unit_s must be positive, got {t}")
    ss = as_statespace(sys, "scale_time")
    return _same_type(sys, ss, ss.A * t, ss.B * t, ss.C, ss.D)


def scale_output(sys: Any, factor: float) -> Any:
    """The same plant with its output expressed in new units, ``y_new = factor * y``.

    ``factor`` is the number of new output units in one old unit (``1e-3`` for um -> mm), so
    ``C -> factor C`` and ``D -> factor D``; ``A``, ``B`` and the state are unchanged and
    ``G_new = factor G`` exactly.

    Raises
    ------
    ParameterError
        If ``factor`` is zero or not finite.
    """
    f = _finite_nonzero(factor, "output factor")
    ss = as_statespace(sys, "scale_output")
    return _same_type(sys, ss, ss.A, ss.B, ss.C * f, ss.D * f)


def scale_input(sys: Any, factor: float) -> Any:
    """The same plant with its input expressed in new units, ``u_new = factor * u``.

    ``factor`` is the number of new input units in one old unit (same convention as
    :func:`scale_output`; ``1e3`` for V -> mV). The plant sees ``u = u_new / factor``, so
    ``B -> B / factor`` and ``D -> D / factor``; ``G_new = G / factor`` exactly.

    Raises
    ------
    ParameterError
        If ``factor`` is zero or not finite.
    """
    f = _finite_nonzero(factor, "input factor")
    ss = as_statespace(sys, "scale_input")
    return _same_type(sys, ss, ss.A, ss.B / f, ss.C, ss.D / f)

"""Plant models: well-conditioned realizations, units and canonical forms (the first stage).

It turns the ways users describe a SISO plant (poles/zeros/gain, a sum of second-order modes)
into python-control :class:`~control.StateSpace` objects (:mod:`.realize`), changes their units
(:mod:`.scaling`), finds a numerator and denominator that share a root (:mod:`.coprime`), and
extracts the coefficients ``a``, ``b`` of method.md section 1 that the symbolic design works
with (:mod:`.canonical`).
"""

from .canonical import canonical_coefficients, observer_form, theta_true
from .coprime import COMMON_ROOT_RTOL, CommonRoot, nearest_common_root
from .realize import as_statespace, conjugate_pairs, from_zpk, modal_sum
from .scaling import scale_input, scale_output, scale_time

__all__ = [
    "COMMON_ROOT_RTOL",
    "CommonRoot",
    "as_statespace",
    "canonical_coefficients",
    "conjugate_pairs",
    "from_zpk",
    "modal_sum",
    "nearest_common_root",
    "observer_form",
    "scale_input",
    "scale_output",
    "scale_time",
    "theta_true",
]

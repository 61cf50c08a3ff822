"""What ``darcgen design`` writes for a case: code, C parameter headers, JSON, certificates.

The code comes from the emitters; the parameter header (``templates/c99/params.h.jinja``) holds
the case's P as a ``static const <name>_params`` initializer, so firmware links the numbers
the certificates were computed for.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from ..certificates import Report
from ..design import Design, derive
from ..discretization import discrete_slices, discretization
from ..emit import output_files, render
from ..emit.core import render_template
from ..emit.identify import identify_files
from ..emit.step import prepared_constants
from ..identification import ARRAYS, identifier_slices
from .model import UNIT_FIX, Model, held, out_of_range

__all__ = ["code_files", "design_files", "design_names", "params_header"]


def code_files(design: Design, name: str) -> dict[str, str]:
    """NumPy, C (double), C (float, ``<name>_float``) and equations of ``design``."""
    files = render(design, name, ("numpy", "c", "md"))
    files.update(render(design, f"{name}_float", ("c",), float_build=True))
    return files


def _c_literal(x: float, float_build: bool, negligible: bool = False) -> str:
    """A C literal that round-trips: %.17g for double, %.9g with an F suffix for float.

    Raises ValueError for a value the build's type cannot hold (non-finite, or a float that
    would overflow, or round to zero unless ``negligible``: an entry of D, written as the 0
    the float holds): the compiler would reject the header, or firmware would run on inf or 0
    where P has a number.
    """
    if out_of_range(x, float_build, negligible):
        raise ValueError(f"{x:.4g}, out of the range of {'float' if float_build else 'double'}")
    value = float(x) if held(x, float_build) != 0.0 or x == 0.0 else 0.0
    text = format(value, ".9g" if float_build else ".17g")
    if not any(c in text for c in ".en"):
        text += ".0"
    return text + ("F" if float_build else "")


def params_header(model: Model, design: Design, name: str, float_build: bool) -> str:
    """``<name>_params.h``: the case's P as a ``static const <name>_params`` initializer.

    Designated initializers name every field, so the header stays correct if a reader reorders
    nothing and fails to compile if the struct ever changes shape. The design model's theta
    (the value to start theta_hat at) comes with it, since firmware must initialise x with it,
    and, for a case with a sampling period ts, the discretization ``<NAME>_DISCRETE`` that
    ``<name>_step`` takes (computed here, since firmware has no matrix exponential).
    """
    def literals(key: str, values: Any, negligible: bool = False) -> list[str]:
        try:
            return [_c_literal(v, float_build, negligible) for v in values]
        except ValueError as exc:
            raise model.case.error("[units]", f"{name}_params.h: {key} holds {exc}; "
                                   + UNIT_FIX) from None

    fields = []
    for key, sl in model.shape.param_slices.items():
        values = literals(key, model.P[sl])
        fields.append((key, values[0] if key == "delta" else "{" + ", ".join(values) + "}"))
    sim = model.simulation()
    discrete, loop = [], {}
    if sim.ts > 0:  # the exact step's matrices for the case's step, Ts / multirate
        # and how often to call it: a multirate case stepped once per Ts diverged
        step = {"rk4": "step_rk4", "exact": "step"}[sim.step_method]
        loop = {"ts": f"{sim.ts:.6g}", "multirate": sim.multirate,
                "step": step + ("_compensated" if float_build else "")}
        D = discretization(model.shape, model.P, sim.update)
        for key, sl in discrete_slices(model.shape).items():
            values = literals(f"{name.upper()}_DISCRETE.{key}", D[sl], negligible=True)
            discrete.append((key, values[0] if key == "ts" else "{" + ", ".join(values) + "}"))
        # and the step's constants of P, as <name>_prepare computes them: D is ready to use
        with np.errstate(over="ignore", invalid="ignore"):  # a non-finite one is refused below
            prepared = prepared_constants(design, model.P, sim.update)
        constants = literals(f"{name.upper()}_DISCRETE.c", prepared, negligible=True)
        if constants:
            discrete.append(("c", "{" + ", ".join(constants) + "}"))
    return render_template(
        "c99/params.h.jinja",
        discrete=discrete,
        loop=loop,
        case_file=model.case.file,
        name=name,
        NAME=name.upper(),
        units=model.units.internal(),
        fields=fields,
        theta=", ".join(literals(f"{name.upper()}_THETA_HAT0", model.theta)),
    )


def identifier_header(model: Model, name: str) -> str:
    """``<name>_identify_params.h``: the case's identifier constants as a ``static const
    <name>_identifier`` and when to call it (method.md §23)."""
    settings = model.identifier()
    assert settings is not None
    fields = []
    for key, sl in identifier_slices(model.shape, settings.removed).items():
        values = [_c_literal(v, False) for v in settings.constants[sl]]
        fields.append((key, "{" + ", ".join(values) + "}" if key in ARRAYS else values[0]))
    return render_template("c99/identify_params.h.jinja", case_file=model.case.file, name=name,
                           NAME=name.upper(), units=model.units.internal(), fields=fields,
                           first=settings.first, last=settings.last, every=settings.every,
                           least=settings.least, rate=settings.rate,
                           iterations=settings.iterations)  # fmt: skip


def design_files(model: Model, report: Report) -> dict[str, str]:
    """Every file of ``darcgen design``: code, parameter headers, JSON and certificates."""
    name = model.case.name
    design = derive(model.shape, zero=model.case.zero)  # once: the code and both headers
    files = code_files(design, name)
    files[f"{name}_params.h"] = params_header(model, design, name, False)
    files[f"{name}_float_params.h"] = params_header(model, design, f"{name}_float", True)
    n, m = model.shape.n, model.shape.m
    a, b = model.theta[:n], model.theta[n : n + m + 1]
    record = {
        "name": name,
        "case": model.case.file,
        "units": model.units.internal(),
        "shape": model.shape.as_dict(),
        "P": model.P.tolist(),
        "parameters": {k: model.P[sl].tolist() for k, sl in model.shape.param_slices.items()},
        "theta_names": model.shape.theta_names(),
        "theta_hat0": model.theta.tolist(),
        "design_model": {"minus_a": a.tolist(), "b": b.tolist(),
                         "reduced": model.case.reduction is not None,
                         "from": "[plant]" if model.case.design_model is None
                         else "[design_model]"},  # fmt: skip
        "certificates": report.as_dict(),
    }
    basis = model.basis()
    if basis is not None:  # what firmware must feed as q: q_j(t) in internal time units
        record["basis"] = {"t_on": basis.t_on, "q": [
            {"kind": kind, "omega": omega} for kind, omega in basis.terms]}  # fmt: skip
    settings = model.identifier()
    if settings is not None:  # the fit's code and constants, for firmware's background task
        files.update(identify_files(model.shape, settings.removed, name))
        files[f"{name}_identify_params.h"] = identifier_header(model, name)
        record["identifier"] = {"constants": settings.constants.tolist(),
                                "first": settings.first, "last": settings.last,
                                "every": settings.every, "least": settings.least,
                                "iterations": settings.iterations, "rate": settings.rate}
    files[f"{name}_params.json"] = json.dumps(record, indent=2, default=float) + "\n"
    files[f"{name}_certificates.txt"] = certificate_text(model, report) + "\n"
    return files


def certificate_text(model: Model, report: Report) -> str:
    """The certificates' lines and the units their numbers are in: the checks run on P, which
    is in the case's internal units, so a zero at -0.1 is -0.1 rad/ms, not rad/s."""
    u, rho = model.units, model.shape.rho
    per_time = u.internal_time if rho == 1 else f"{u.internal_time}^{rho}"
    return (f"{report}\n(internal units: zeros and poles in rad/{u.internal_time}, b_m in "
            f"{u.internal_output}/({u.internal_input} {per_time}), gains as in [gains])")


def design_names(name: str, identifier: bool = True) -> list[str]:
    """Every file name ``darcgen design`` may write for case ``name`` (the ones it owns, so a
    rerun replaces them); without ``identifier``, those of a case without [identifier]."""
    code = output_files(name, ("numpy", "c", "md")) + output_files(f"{name}_float", ("c",))
    extra = ["_params.h", "_float_params.h", "_params.json", "_certificates.txt"]
    if identifier:
        extra += ["_identify.h", "_identify.c", "_identify.py", "_identify_params.h"]
    return code + [name + suffix for suffix in extra]

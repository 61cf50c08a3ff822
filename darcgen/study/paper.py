"""The seed paper's data: the VCM model of its Table 1 and the tables the report compares with.

``darcgen/data/vcm.toml`` holds them as published (plus the gain, which the paper omits and
which is pinned from its Table 2); the study's truth plant, seek and runout are the shipped case
file ``darcgen/cases/vcm.toml`` (:func:`paper_scenario` is the paper's version of the
seek and runout).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..analysis.disturbances import Runout
from ..analysis.metrics import TIME_UNIT_S, Scenario
from ..exceptions import CaseError, ParameterError
from ..plant import conjugate_pairs, from_zpk

if TYPE_CHECKING:
    import control

__all__ = ["VCM_DATA_PATH", "paper_scenario", "vcm_data", "vcm_full_model"]

#: The VCM case data (the seed paper's Tables 1-5), shipped inside the package.
VCM_DATA_PATH: Path = Path(__file__).resolve().parent.parent / "data" / "vcm.toml"


def vcm_data() -> dict[str, Any]:
    """Parsed VCM case data (``darcgen/data/vcm.toml``: the seed paper's tables).

    Read from the copy inside the package, so an installed darcgen needs no checkout. A fresh
    dict is returned on every call, so callers may modify it.

    Raises
    ------
    CaseError
        If the file is missing or not valid TOML, or lacks one of the ``[full]`` keys.
    """
    try:
        with VCM_DATA_PATH.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise CaseError(f"{VCM_DATA_PATH}: VCM case data file is missing") from None
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{VCM_DATA_PATH}: not valid TOML ({exc})") from None
    full = data.get("full")
    if not isinstance(full, dict):
        raise CaseError(f"{VCM_DATA_PATH}: table [full] is missing")
    for key in ("poles_re", "poles_im", "zeros_re", "zeros_im", "zeros_real", "gain"):
        if key not in full:
            raise CaseError(f"{VCM_DATA_PATH}: key [full].{key} is missing")
    return data


def vcm_full_model() -> control.StateSpace:
    """The seed paper's 12th-order VCM model (Table 1), input V, output um, time s.

    Biproper (12 poles, 12 zeros, so ``D = gain``), non-minimum phase, DC gain about
    +93.6 um/V. See ``[full.gain_note]`` in the data file for how the gain was pinned.

    Raises
    ------
    CaseError
        If the data file is malformed.
    """
    import control

    full = vcm_data()["full"]
    try:
        poles = conjugate_pairs(full["poles_re"], full["poles_im"])
        zeros = conjugate_pairs(full["zeros_re"], full["zeros_im"], full["zeros_real"])
        sys = from_zpk(zeros, poles, full["gain"])
    except ParameterError as exc:
        raise CaseError(f"{VCM_DATA_PATH}: [full] does not define a plant: {exc}") from None
    return control.ss(sys.A, sys.B, sys.C, sys.D, inputs=["u"], outputs=["y"], name="vcm")


def paper_scenario(profile_order: int = 4) -> Scenario:
    """The seek and runout of the paper's ``[seek]`` and ``[runout]`` tables, in ms and um.

    The same scenario as the shipped case file's, but computed from the paper's numbers (the
    runout's frequencies as rad/s divided by pi); the study's quintic variants use it, and their
    small final errors differ in the eighth digit between the two.

    Raises
    ------
    CaseError
        A table that is missing or malformed.
    """
    data = vcm_data()
    try:
        seek, runout = data["seek"], data["runout"]
        pitch = float(seek["track_pitch_um"])

        def terms(key: str) -> tuple[tuple[float, float], ...]:
            return tuple((float(a), float(w) * math.pi * TIME_UNIT_S) for a, w in runout[key])

        return Scenario(
            y_f=int(seek["tracks"]) * pitch,
            t_f=float(seek["t_f"]) / TIME_UNIT_S,
            horizon=float(seek["horizon"]) / TIME_UNIT_S,
            track_um=pitch,
            runout=Runout(t_on=float(runout["t_on"]) / TIME_UNIT_S,
                          constant=float(runout["constant"]),
                          cos_terms=terms("cos_terms"), sin_terms=terms("sin_terms")),
            profile_order=profile_order,
        )  # fmt: skip
    except (KeyError, TypeError, ValueError) as exc:
        raise CaseError(f"{VCM_DATA_PATH}: [seek] or [runout] is malformed: {exc!r}") from None

"""Write the two headers of the firmware example into a build directory.

* ``vcm_plant.h``: the 12th-order VCM truth plant of ``darcgen/cases/vcm_firmware.toml`` in the
  design's internal units (ms, um, V), discretised with a zero-order hold at the case's sample
  time (25 us), and the seek to run;
* ``vcm_k1_float_params.h``: the case's controller parameters and theta_hat(0) for the float
  controller ``generated/vcm_k1_float`` (what ``darcgen design`` writes as
  ``vcm_firmware_float_params.h``, for this controller's name).

Run by ``make firmware-example``::

    python examples/firmware/make_plant.py --out build/firmware
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import scipy.linalg

from darcgen.cases import CASES_DIR, Model, load
from darcgen.cases.design import params_header
from darcgen.design import derive
from darcgen.shape import Shape

NAME = "vcm_k1_float"
CASE = CASES_DIR / "vcm_firmware.toml"


def model() -> Model:
    built = load(CASE).build()
    if built.shape != Shape(4, 1, 1):
        raise SystemExit(f"{CASE.name} has shape {built.shape.tag}; {NAME} is n4r1k1")
    return built


def _c_list(values: np.ndarray) -> str:
    return "{" + ", ".join(repr(float(v)) for v in np.ravel(values)) + "}"


def plant_header(case: Model) -> str:
    sys, sim, ref = case.truth, case.simulation(), case.reference()
    a, b = np.asarray(sys.A, float), np.asarray(sys.B, float).reshape(-1)
    n = a.shape[0]
    m = scipy.linalg.expm(np.block([[a, b[:, None]], [np.zeros((1, n + 1))]]) * sim.ts)
    ad, bd = m[:n, :n], m[:n, n]
    rows = ",\n    ".join(_c_list(row) for row in ad)
    return f"""/* The VCM truth plant of {CASE.name} (ms, um, V), ZOH at {sim.ts:.6g} ms.
 * Written by examples/firmware/make_plant.py; do not edit. */
#ifndef VCM_PLANT_H
#define VCM_PLANT_H

#define VCM_PLANT_N {n}
#define VCM_DT_MS {sim.ts!r}
#define VCM_SEEK_UM {ref.height!r}
#define VCM_SEEK_MS {ref.time!r}
#define VCM_HORIZON_MS {sim.horizon!r}

static const double vcm_plant_ad[VCM_PLANT_N][VCM_PLANT_N] = {{
    {rows}}};
static const double vcm_plant_bd[VCM_PLANT_N] = {_c_list(bd)};
static const double vcm_plant_c[VCM_PLANT_N] = {_c_list(np.asarray(sys.C, float))};
static const double vcm_plant_d = {float(np.asarray(sys.D, float).reshape(())):.17g};

#endif
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="build directory")
    out = parser.parse_args().out
    case = model()
    design = derive(case.shape, zero=case.case.zero)
    files = {"vcm_plant.h": plant_header(case),
             f"{NAME}_params.h": params_header(case, design, NAME, float_build=True)}  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (out / name).write_text(text)


if __name__ == "__main__":
    main()

"""Write the two headers of the firmware example into a build directory.

* ``vcm_plant.h``: the reduced 4th-order VCM model (ms, um, V), discretised with a zero-order
  hold at the controller's sample time, and the seek to run;
* ``vcm_params.h``: the parameters of the float controller ``vcm_k1_float`` and its initial
  estimate theta_hat(0), in the layout of ``generated/vcm_k1_float/vcm_k1_float.h``.

The controller parameters are PLACEHOLDERS that give a reasonable seek (observer poles at
-5 /ms, a +-50 % box around the model's theta, no robust terms): they are not certified by
method.md §4, and the VCM study will tune them. Everything the example depends on is set in
the constants below. Run by ``make firmware-example``::

    python examples/firmware/make_plant.py --out build/firmware
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import scipy.linalg

from darcgen.shape import Shape

NAME = "vcm_k1_float"
SHAPE = Shape(4, 1, 1)

#: Sample time of the controller, ms (25 us).
DT_MS = 0.025
#: Reduced VCM, ms/um/V: G(s) = (b_3 s^3 + ... + b_0) / (s^4 + a_3 s^3 + ... + a_0).
A = [0.67923, 3.16682, 1.26234, 1.94700]  # a_3 .. a_0
B = [2.49564, 87.4628, 28.1005, 193.122]  # b_3 .. b_0
#: Seek: 648 tracks of 3.945 um in 5 ms (the paper's), simulated for 10 ms.
SEEK_UM, SEEK_MS, HORIZON_MS = round(648 * 3.945, 6), 5.0, 10.0

#: Placeholder controller parameters.
OBSERVER_POLE = 5.0  # 1/ms: det(sI - A0) = (s + 5)^4
BOX = 0.5  # theta_min, theta_max = theta -+ 50 % |theta|
THETA_HAT0 = 1.2  # theta_hat(0) = 1.2 theta: start from a 20 % wrong model
GAINS = {
    "gamma": 1e-4, "w": 0.0, "delta": 0.0,
    "f": [3.0, 3.0], "g": [0.0, 0.0], "kappa": [0.0, 0.0], "d": [1.0, 1.0], "r": [1.0, 1.0],
}  # fmt: skip


def theta() -> np.ndarray:
    """theta = [-a_3, .., -a_0, b_3, .., b_0] (method.md §1)."""
    return np.concatenate([-np.asarray(A), np.asarray(B)])


def plant(dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ad, Bd, C) of the observer canonical form, ZOH-discretised at dt."""
    n = len(A)
    a = np.zeros((n, n))
    a[:, 0] = -np.asarray(A)
    a[:-1, 1:] = np.eye(n - 1)
    m = scipy.linalg.expm(np.block([[a, np.asarray(B)[:, None]], [np.zeros((1, n + 1))]]) * dt)
    return m[:n, :n], m[:n, n], np.eye(n)[0]


def params() -> dict[str, np.ndarray]:
    """Field -> values of the params struct (contract.md layout)."""
    th = theta()
    values = {
        "k_obs": np.poly(-OBSERVER_POLE * np.ones(SHAPE.n))[1:],
        "theta_min": th - BOX * np.abs(th),
        "theta_max": th + BOX * np.abs(th),
    }
    for key, value in GAINS.items():
        values[key] = np.asarray(value, dtype=float)
    for key, sl in SHAPE.param_slices.items():
        size = sl.stop - sl.start
        values[key] = np.broadcast_to(values[key], (size,)) if key != "delta" else values[key]
    return values


def _c_list(values: np.ndarray, suffix: str) -> str:
    """A C initializer list: doubles round-trip (repr), floats as the shortest float32 repr."""
    text = (f"{np.float32(v)}F" if suffix else repr(float(v)) for v in np.ravel(values))
    return "{" + ", ".join(text) + "}"


def plant_header() -> str:
    ad, bd, c = plant(DT_MS)
    rows = ",\n    ".join(_c_list(row, "") for row in ad)
    return f"""/* The reduced VCM (ms, um, V), ZOH at {DT_MS} ms.
 * Written by examples/firmware/make_plant.py; do not edit. */
#ifndef VCM_PLANT_H
#define VCM_PLANT_H

#define VCM_PLANT_N {len(A)}
#define VCM_DT_MS {DT_MS!r}
#define VCM_SEEK_UM {SEEK_UM!r}
#define VCM_SEEK_MS {SEEK_MS!r}
#define VCM_HORIZON_MS {HORIZON_MS!r}

static const double vcm_plant_ad[VCM_PLANT_N][VCM_PLANT_N] = {{
    {rows}}};
static const double vcm_plant_bd[VCM_PLANT_N] = {_c_list(bd, "")};
static const double vcm_plant_c[VCM_PLANT_N] = {_c_list(c, "")};

#endif
"""


def params_header() -> str:
    fields = []
    for key, value in params().items():
        init = _c_list(value, "F")[1:-1] if key == "delta" else _c_list(value, "F")
        fields.append(f"    .{key} = {init},")
    body = "\n".join(fields)
    return f"""/* Placeholder parameters of {NAME}: see the constants of make_plant.py.
 * Written by examples/firmware/make_plant.py; do not edit. */
#ifndef VCM_PARAMS_H
#define VCM_PARAMS_H

#include "{NAME}.h"

static const {NAME}_params vcm_params = {{
{body}
}};

/* theta_hat(0) = {THETA_HAT0} theta */
static const float vcm_theta_hat0[{NAME.upper()}_NTHETA] = {_c_list(THETA_HAT0 * theta(), "F")};

#endif
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="build directory")
    out = parser.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    (out / "vcm_plant.h").write_text(plant_header())
    (out / "vcm_params.h").write_text(params_header())


if __name__ == "__main__":
    main()

"""The firmware example (examples/firmware) on the host: the float VCM controller in its own loop
gives the numbers of darcgen's sampled run."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
FIRMWARE = REPO / "examples" / "firmware"


def test_firmware_example_tracks_the_seek(requires_cc, tmp_path):
    """What `make firmware-example` does (headers from make_plant.py, host build, run) gives
    the numbers of darcgen's own sampled-data run of the same case and float controller."""
    subprocess.run([sys.executable, str(FIRMWARE / "make_plant.py"), "--out", str(tmp_path)],
                   check=True)  # fmt: skip
    exe = tmp_path / "vcm_seek"
    generated = REPO / "generated" / "vcm_k1_float"
    subprocess.run([requires_cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                    "-Wdouble-promotion", "-I", str(generated), "-I", str(tmp_path), "-o",
                    str(exe), str(FIRMWARE / "main.c"), str(generated / "vcm_k1_float.c"),
                    "-lm"], check=True)  # fmt: skip
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    printed = [float(v) for v in re.search(
        r"max \|e\| during the seek ([\d.]+) um, after it ([\d.]+) um, final e ([-\d.]+) um, "
        r"rms u ([\d.]+) V", out).groups()]  # fmt: skip

    from darcgen.cases import CASES_DIR, load
    from darcgen.pipeline import build_controller
    from darcgen.simulation import simulate

    model = load(CASES_DIR / "vcm_firmware.toml").build()
    sim, ref = model.simulation(), model.reference()
    ctl = build_controller(model.shape, "vcm_k1_float", float_build=True)
    res = simulate(model.truth, ctl, model.P, sim.horizon, sim.step, mode="sampled",
                   reference=ref.signal(model.shape.nyr), x0=model.x0())  # fmt: skip
    seek = res.time <= ref.time
    expected = [np.max(np.abs(res.e[seek])), np.max(np.abs(res.e[~seek])), res.e[-1],
                np.sqrt(np.mean(res.u**2))]  # fmt: skip
    assert expected[0] > 1.0  # a real seek error, not a trivial agreement
    np.testing.assert_allclose(printed, expected, rtol=1e-3)

"""The float C on its target (Cortex-M4F cross-compile) and the firmware example on the host."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from emit_support import c_files, name_of

from darcgen.build import cross
from darcgen.build.cross import cross_compile, parse_stack_usage
from darcgen.exceptions import CompilerError
from darcgen.shape import Shape

REPO = Path(__file__).resolve().parent.parent
FIRMWARE = REPO / "examples" / "firmware"


def test_parse_stack_usage():
    su = "c.c:12:6:ctl_rhs\t184\tstatic\nc.c:90:6:ctl_step\t296\tstatic\n\n"
    assert parse_stack_usage(su) == {"ctl_rhs": 184, "ctl_step": 296}


def test_cross_compile_needs_the_toolchain(monkeypatch, tmp_path):
    monkeypatch.setattr(cross, "find_arm", lambda: None)
    with pytest.raises(CompilerError, match="arm-none-eabi-gcc"):
        cross_compile({}, "x", tmp_path)


@pytest.mark.parametrize("shape", [Shape(4, 1, 1), Shape(4, 1, 3)], ids=["n4r1k1", "n4r1k3"])
def test_float_build_cross_compiles_for_cortex_m4(shape, requires_arm, tmp_path, record_property):
    name = name_of(shape, float_build=True)
    fp = cross_compile(c_files(shape, float_build=True), name, tmp_path)
    record_property("text", fp.text)
    record_property("stack", fp.chain(name))
    assert fp.data == 0 and fp.bss == 0  # no globals
    api = {f"{name}_{fn}" for fn in ("rhs", "law", "init_chain", "check_params", "prepare",
                                     "discrete_size", "step", "step_compensated", "step_rk4",
                                     "step_rk4_compensated")}  # fmt: skip
    helpers = {f"{name}_{fn}" for fn in ("increment", "increment_exact", "clamp", "finite",
                                         "inputs_ok", "hold", "accept",
                                         "finish")}  # static, may be inlined  # fmt: skip
    assert api <= set(fp.stack) <= api | helpers
    assert 0 < fp.text < 64 * 1024
    assert fp.chain(name) < 4096  # the sampling interrupt's stack budget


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

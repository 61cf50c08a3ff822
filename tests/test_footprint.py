"""The float C on Cortex-M cores, executed in an emulator: sizes, stack, cycles, and results
equal to the host build's."""

from __future__ import annotations

import functools
import types

import numpy as np
import pytest
from emit_support import DISTURBED, c_controller, c_files, inputs, name_of
from scripts import load_script

from darcgen.exceptions import CompilerError, DarcgenError
from darcgen.shape import Shape

for _module in ("unicorn", "capstone", "elftools"):
    pytest.importorskip(_module, reason=f"{_module} is not installed (pip install {_module})")

from darcgen.build import footprint as fpm  # noqa: E402
from darcgen.build.footprint import TARGETS, Out, execute, footprint  # noqa: E402

SHAPES = [Shape(2, 1, 1), Shape(4, 1, 1)]
IDS = [s.tag for s in SHAPES]

#: A loop of known length and mix, in assembly so that no compiler version changes it: a
#: 3-register PUSH, 10 rounds of (VADD, VDIV, VLDR, VSTR, SUBS, BNE), an IT block whose VMOV
#: fails its condition, and the return by a POP into pc. s0 ends at s0 + 10 s1; p[1] = p[0].
MIX_C = r"""
__asm__(
    ".syntax unified\n"
    ".thumb\n"
    ".global mix\n"
    ".type mix, %function\n"
    ".thumb_func\n"
    "mix:\n"
    "    push {r4, r5, lr}\n"
    "    movs r1, #10\n"
    "1:  vadd.f32 s0, s0, s1\n"
    "    vdiv.f32 s2, s0, s1\n"
    "    vldr s3, [r0]\n"
    "    vstr s3, [r0, #4]\n"
    "    subs r1, r1, #1\n"
    "    bne 1b\n"
    "    cmp r1, #0\n"
    "    it ne\n"
    "    vmovne.f32 s0, s2\n"
    "    pop {r4, r5, pc}\n"
    ".size mix, .-mix\n");
"""


@pytest.fixture(scope="module")
def arm(requires_arm):
    return requires_arm


@functools.cache
def measured(shape: Shape, target: str) -> fpm.Footprint:
    """The footprint of a shape's float pair on a target, on the conformance inputs."""
    P, cases = inputs(shape)
    name = name_of(shape, float_build=True)
    return footprint(c_files(shape, float_build=True), name, shape, target, P=P, case=cases[0])


@pytest.mark.parametrize("target", sorted(TARGETS))
def test_known_instruction_mix_gives_its_count_and_cycles(target, arm, tmp_path):
    tgt = TARGETS[target]
    obj = fpm.compile_object({"mix.c": MIX_C}, "mix.c", tgt, tmp_path)
    image = fpm.link(tgt, [obj], "mix", tmp_path)
    run = execute(image, "mix", [np.array([1.5, 0.0]), 0.5, 0.25], returns_float=True)

    c, refill, rounds = tgt.cycles, tgt.refill, 10
    push = pop = c["multi"] + 3 * c["per_word"]
    body = c["fp"] + c["fp_div"] + c["fp_load"] + c["fp_store"] + c["alu"] + c["branch"]
    tail = c["alu"] + c["alu"] + c["skipped"] + pop + refill  # cmp, it, vmovne, pop {.., pc}
    assert run.instructions == 2 + 6 * rounds + 4
    assert run.cycles == push + c["alu"] + rounds * body + (rounds - 1) * refill + tail
    assert run.stack == 12  # the PUSH, found by the stack paint
    assert run.mix["fp_div"] == rounds and run.mix["skipped"] == 1  # the VMOVNE
    p, s0 = run.outputs
    np.testing.assert_array_equal(p, [1.5, 1.5])
    assert s0 == 0.5 + rounds * 0.25  # exact in binary; the skipped VMOV did not run
    # each instruction once, the loop's branch not taken, the return taken; the skipped
    # VMOV priced as a FP move
    static = push + c["alu"] + body + c["alu"] + c["alu"] + c["fp"] + pop + refill
    assert fpm.static_cycles(image, "mix") == static


@pytest.mark.parametrize("target", sorted(TARGETS))
@pytest.mark.parametrize("shape", [*SHAPES, DISTURBED], ids=[*IDS, DISTURBED.tag])
def test_emulated_calls_equal_the_host_float_build(shape, target, arm, requires_cc):
    """Same C, same rounding (-ffp-contract=off on both, IEEE single on both): the emulated
    _step, _rhs and _law give the host's numbers bit for bit, so the emulator ran the code."""
    P, cases = inputs(shape)
    case = cases[0]
    host = c_controller(shape, requires_cc, float_build=True)
    fp = measured(shape, target)
    x_next, u_step = host.step(case.x, case.y, case.yr, case.q, P, case.dt, method="exact")
    x_rk4, u_rk4 = host.step(case.x, case.y, case.yr, case.q, P, case.dt, method="rk4")
    xdot, u, z = host.rhs(case.x, case.y, case.yr, case.q, P)
    law = host.law(case.x, case.y, case.yr, case.q, P)

    step_p, _, step_x, *_, step_u = fp.calls["step"].outputs  # P, D, x, yr, (q,) u
    np.testing.assert_array_equal(step_x, x_next)
    np.testing.assert_array_equal(step_u, [u_step])
    np.testing.assert_array_equal(step_p, np.float32(P))  # inputs untouched
    _, rk4_x, *_, rk4_u = fp.calls["step_rk4"].outputs  # P, x, yr, (q,) u
    np.testing.assert_array_equal(rk4_x, x_rk4)
    np.testing.assert_array_equal(rk4_u, [u_rk4])
    *_, rhs_xdot, rhs_u, rhs_z = fp.calls["rhs"].outputs
    np.testing.assert_array_equal(rhs_xdot, xdot)
    np.testing.assert_array_equal(rhs_u, [u])
    np.testing.assert_array_equal(rhs_z, z)
    assert fp.calls["law"].outputs[-1] == law
    assert not np.allclose(x_next, case.x)  # a real step, not a copy
    # the compensated steps (what float firmware calls) from xc = 0: the same u and x up to
    # float rounding (contract.md), and more cycles than the plain steps
    _, _, comp_x, comp_xc, *_, comp_u = fp.calls["step_compensated"].outputs
    np.testing.assert_allclose(comp_x, x_next, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(comp_u, [u_step], rtol=1e-4, atol=1e-6)
    _, rk4c_x, rk4c_xc, *_, rk4c_u = fp.calls["step_rk4_compensated"].outputs
    np.testing.assert_allclose(rk4c_x, x_rk4, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(rk4c_u, [u_rk4])  # u is read before the update
    assert np.all(np.isfinite(comp_xc)) and np.all(np.isfinite(rk4c_xc))
    assert fp.calls["step_compensated"].cycles > fp.calls["step"].cycles
    assert fp.calls["step_rk4_compensated"].cycles > fp.calls["step_rk4"].cycles


@pytest.mark.parametrize("target", sorted(TARGETS))
@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_no_globals_and_the_stack_chain_of_step(shape, target, arm):
    fp = measured(shape, target)
    name = name_of(shape, float_build=True)
    assert fp.data == 0 and fp.bss == 0  # no globals
    assert fp.text > 0
    assert fp.stack_chain[0][0] == f"{name}_step"
    # the fused step evaluates the law itself and clamps by selections: nothing below it
    assert len(fp.stack_chain) == 1
    assert all(nbytes > 0 for _, nbytes in fp.stack_chain)
    assert fp.stack < 4096  # the sampling interrupt's stack budget
    # the emulator's deepest stack write: at most the static chain, short of it at most by
    # a few words of frame padding that nothing writes
    used = fp.calls["step"].stack
    assert fp.stack - 16 <= used <= fp.stack


@pytest.mark.parametrize("target", sorted(TARGETS))
@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_static_estimate_of_straight_line_code_matches_the_measurement(shape, target, arm):
    """_law is straight-line code but for one select (b_low), so counting each instruction
    once must land within 1 % of the execution. _rhs adds the projection's short branches,
    whose both arms the static count prices: at or above the execution, within 10 %. The
    RK4 step's loops are counted once: below the execution. The fused _step is one program
    (the law's values once, with its constants of P prepared in D) and the unrolled update:
    it costs less than one rhs (the former step was one rhs plus the update), so less than
    half the RK4 step. (Its excess over _law is no measure of the update: _law alone computes
    its constants of P each call, the step reads them from D, and the spills of the two
    programs differ.) Its static count adds what a good sample does not
    run (the refusals): within 20 % above the execution."""
    fp = measured(shape, target)
    law, rhs, step, rk4 = (fp.calls[fn] for fn in ("law", "rhs", "step", "step_rk4"))
    assert abs(law.cycles_static - law.cycles) <= 0.01 * law.cycles, law
    assert rhs.cycles <= rhs.cycles_static <= 1.1 * rhs.cycles, rhs
    assert (step.cycles, step.cycles_static) == (fp.cycles_measured, fp.cycles_static)
    assert 4 * rhs.cycles < rk4.cycles_static < rk4.cycles
    assert law.instructions < fp.instructions_executed
    assert fp.cycles_measured < rhs.cycles
    assert fp.cycles_measured < 0.5 * rk4.cycles
    assert fp.cycles_measured <= fp.cycles_static <= 1.2 * fp.cycles_measured


def test_stack_chain_finds_the_frames_of_gcc_clones():
    """gcc's -fstack-usage names f.constprop.0.isra.0 (a chunked rhs part, the (5, 2, 3) law)
    f.constprop.isra, and f.isra.0 f.isra: both found ('no -fstack-usage entry' before)."""
    callees = {"c_step": [("c_rhs_part1.constprop.0.isra.0", False), ("c_hold.isra.0", True)],
               "c_rhs_part1.constprop.0.isra.0": [], "c_hold.isra.0": []}  # fmt: skip
    image = types.SimpleNamespace(calls=callees.__getitem__)
    frames = {"c_step": 100, "c_rhs_part1.constprop.isra": 40, "c_hold.isra": 8}
    assert fpm.stack_chain(image, frames, "c_step") == (
        ("c_step", 100), ("c_rhs_part1.constprop.0.isra.0", 40))  # fmt: skip


def test_parse_stack_usage():
    su = "c.c:12:6:ctl_rhs\t184\tstatic\nc.c:90:6:ctl_step\t296\tstatic\n\n"
    assert fpm.parse_stack_usage(su) == {"ctl_rhs": 184, "ctl_step": 296}


@pytest.mark.parametrize("shape", [Shape(4, 1, 1), Shape(4, 1, 3)], ids=["n4r1k1", "n4r1k3"])
def test_the_object_holds_the_contract_and_its_static_helpers(shape, arm, tmp_path):
    """The cross-compiled float object defines every contract function, nothing but static
    helpers besides (which gcc may inline), no globals, and fits a small part's flash."""
    name = name_of(shape, float_build=True)
    obj = fpm.compile_object(c_files(shape, float_build=True), f"{name}.c",
                             TARGETS["cortex-m4f"], tmp_path)  # fmt: skip
    frames = fpm.parse_stack_usage(obj.with_suffix(".su").read_text())
    api = {f"{name}_{fn}" for fn in ("rhs", "law", "init_chain", "check_params", "prepare",
                                     "discrete_size", "step", "step_compensated", "step_rk4",
                                     "step_rk4_compensated")}  # fmt: skip
    helpers = {f"{name}_{fn}" for fn in ("increment", "increment_exact", "clamp", "finite",
                                         "inputs_ok", "hold", "accept", "finish")}  # fmt: skip
    assert api <= set(frames) <= api | helpers
    sizes = fpm.section_sizes(obj)
    assert sizes["data"] == 0 and sizes["bss"] == 0
    assert 0 < sizes["text"] < 64 * 1024


def test_unknown_target_is_rejected(tmp_path):
    with pytest.raises(DarcgenError, match="unknown target 'cortex-m0'; expected one of"):
        footprint({}, "x", Shape(2, 1, 1), "cortex-m0", workdir=tmp_path)


def test_footprint_needs_the_toolchain(monkeypatch, tmp_path):
    monkeypatch.setattr(fpm, "find_arm_cc", lambda: None)
    with pytest.raises(CompilerError, match="arm-none-eabi-gcc"):
        footprint({}, "x", Shape(2, 1, 1), workdir=tmp_path)


def test_a_library_call_fails_the_bare_metal_link(arm, tmp_path):
    """The link has no C library: code that needs one (here sinf) is refused, naming the link,
    not measured."""
    tgt = TARGETS["cortex-m4f"]
    src = {"lib.c": "float sinf(float);\nfloat f(float x) { return sinf(x); }\n"}
    obj = fpm.compile_object(src, "lib.c", tgt, tmp_path)
    with pytest.raises(CompilerError, match="rejected the link of f: .*sinf"):
        fpm.link(tgt, [obj], "f", tmp_path)


def test_a_call_that_never_returns_is_reported(arm, tmp_path):
    tgt = TARGETS["cortex-m4f"]
    src = {"spin.c": "void spin(volatile float *p) { for (;;) *p += 1.0F; }\n"}
    image = fpm.link(tgt, [fpm.compile_object(src, "spin.c", tgt, tmp_path)], "spin", tmp_path)
    with pytest.raises(fpm.EmulatorError, match="did not return within 1000 instructions"):
        execute(image, "spin", [Out(1)], limit=1000)


#: One spill (a VSTR and a VLDR through sp) beside a load and a store through r0 and the
#: VPUSH/VPOP of the frame, which bench_footprint's spill count must leave out.
SPILL_C = r"""
__asm__(
    ".syntax unified\n"
    ".thumb\n"
    ".global spill\n"
    ".type spill, %function\n"
    ".thumb_func\n"
    "spill:\n"
    "    vpush {d8}\n"
    "    vstr s0, [sp, #4]\n"
    "    vldr s16, [r0]\n"
    "    vstr s16, [r0, #4]\n"
    "    vldr s0, [sp, #4]\n"
    "    vpop {d8}\n"
    "    bx lr\n"
    ".size spill, .-spill\n");
"""


@pytest.mark.parametrize("target", sorted(TARGETS))
def test_bench_counts_the_loads_and_stores_through_sp_as_spills(target, arm, tmp_path):
    """bench/bench_footprint.py's spills column: the FP loads and stores through sp, priced."""
    bench = load_script("bench/bench_footprint.py")
    tgt = TARGETS[target]
    fpm.link(tgt, [fpm.compile_object({"spill.c": SPILL_C}, "spill.c", tgt, tmp_path)], "spill",
             tmp_path)  # fmt: skip
    spilled = bench.spill_cycles(tmp_path / f"spill.{target}.elf", target, "spill")
    assert spilled == tgt.cycles["fp_store"] + tgt.cycles["fp_load"]

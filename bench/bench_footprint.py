"""Firmware benchmark: one ``<name>_step`` of the float C on Cortex-M cores.

Per shape and target (``darcgen.build.footprint``): cycles of one ``_step`` executed in the
emulator and priced by the target's cycle model, the static estimate from the disassembly
along its call graph, .text, the stack chain of ``_step``, and the measured time at the
target's typical clock as a fraction of the VCM's 25 us sample (40 kHz servo interrupt).

Run through bench/run.py, or as a script. Needs arm-none-eabi-gcc, unicorn, capstone and
pyelftools.
"""

from __future__ import annotations

import importlib.util
import tempfile
from pathlib import Path

from darcgen.build.driver import sample_inputs
from darcgen.build.footprint import TARGETS, find_arm_cc, footprint, load_image
from darcgen.design import derive
from darcgen.emit import render
from darcgen.shape import Shape

#: (shape, gains fixed at 0): the general laws, and (4,1,3) with kappa fixed (method.md §3.6),
#: the form a tuning without kappa (the VCM's) can ship.
SHAPES: list[tuple[Shape, tuple[str, ...]]] = [
    (Shape(4, 1, 1), ()), (Shape(4, 1, 3), ()), (Shape(4, 1, 3), ("kappa",))]
SAMPLE = 25e-6  # s
MODULES = ("unicorn", "capstone", "elftools")  # the emulator, the disassembler, the ELF reader


def run() -> None:
    print("== firmware: one <name>_step of the float C, executed on Cortex-M cores ==")
    missing = [m for m in MODULES if importlib.util.find_spec(m) is None]
    if find_arm_cc() is None:
        missing.insert(0, "arm-none-eabi-gcc")
    if missing:
        print(f"not installed: {', '.join(missing)}; nothing measured")
        return
    print(f"{'(n,rho,k)':>10} {'zero':>6} {'target':>11} {'rk4':>8} {'rk4 comp':>8} "
          f"{'cycles':>8} {'comp':>6} {'static':>8} {'spills':>7} {'rhs':>6} {'law':>6} "
          f"{'instr':>7} {'.text':>8} {'stack':>7} {'used':>6} {'clock':>8} {'time':>8} "
          f"{'of 25 us':>9}")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="bench_footprint-") as tmp:
        for shape, zero in SHAPES:
            name = f"b_{shape.tag}_f"
            files = render(derive(shape, zero=zero), name, "c", float_build=True)
            P, cases = sample_inputs(shape, 1)
            for key in zero:
                P[shape.param_slices[key]] = 0.0
            for target in TARGETS.values():
                work = Path(tmp) / f"{name}_{'_'.join(zero)}_{target.name}"
                fp = footprint(files, name, shape, target.name, P=P, case=cases[0], workdir=work)
                seconds, used = fp.seconds(), fp.calls["step"].stack
                spilled = spill_cycles(work / f"{name}_step.{target.name}.elf", target.name,
                                       f"{name}_step")  # fmt: skip
                dims, fixed = str((shape.n, shape.rho, shape.k)), ",".join(zero) or "-"
                comp, rk4_comp = (fp.calls[key].cycles for key in
                                  ("step_compensated", "step_rk4_compensated"))  # fmt: skip
                print(f"{dims:>10} {fixed:>6} {target.name:>11} {fp.calls['step_rk4'].cycles:8d} "
                      f"{rk4_comp:8d} {fp.cycles_measured:8d} {comp:6d} "
                      f"{fp.cycles_static:8d} {spilled:7d} "
                      f"{fp.calls['rhs'].cycles:6d} {fp.calls['law'].cycles:6d} "
                      f"{fp.instructions_executed:7d} {fp.text:6d} B "
                      f"{fp.stack:5d} B {used:4d} B {target.clock_hz / 1e6:4.0f} MHz "
                      f"{seconds * 1e6:5.1f} us {seconds / SAMPLE:8.1%}")  # fmt: skip
    print("rk4: one _step_rk4 (4 RK4 stages, the former step), measured; rk4 comp, comp: "
          "_step_rk4_compensated and _step_compensated measured (the update summed by Kahan's "
          "method from xc = 0: what contract.md tells float firmware to call, and what "
          "darcgen footprint CASE budgets; the exact one is fused as _step is); cycles: one _step "
          "(the exact step fused: one program of its own with its constants of P prepared in "
          "D by _prepare, not counted; the linear states by D, unrolled) run in unicorn on "
          "sample_inputs, priced by the target's cycle model (darcgen/build/footprint.py: M4 "
          "from its TRM, M7 single-issue, no wait states); static: the same model over the "
          "disassembly along the call graph, loops once; spills: of static, _step's FP loads "
          "and stores through sp (the law's values the registers cannot hold); rhs, law: one "
          "call of each alone, measured (the law with its constants of P computed every call). -O2 "
          "-ffp-contract=off float build; stack: -fstack-usage frames along the deepest call "
          "chain of _step; used: the stack the emulated _step wrote; zero: the gains the law "
          "was derived with fixed at 0 (method.md §3.6), run with them at 0.")


def spill_cycles(elf: Path, target: str, fn: str) -> int:
    """Static cycles of ``fn``'s FP loads and stores through sp: its spills, which dominate
    what (4,1,3)'s step costs beyond its arithmetic (method.md §11, "Cost")."""
    body = load_image(elf, TARGETS[target]).body(fn)
    return sum(i.cost for i in body if i.cls in ("fp_load", "fp_store") and "[sp" in i.text)


if __name__ == "__main__":
    run()

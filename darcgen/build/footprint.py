"""What one ``<name>_step`` costs on a Cortex-M: sizes, stack, and cycles measured by running it.

The float C pair runs inside the servo interrupt, so its budget is cycles per sample, not just
bytes. This module cross-compiles the pair for a target (``-O2 -ffp-contract=off``, so the
code rounds like the host build and the results can be compared bit for bit), links it at a
fixed address with no C library, loads the ELF into the unicorn emulator (Thumb, M-class CPU
model of the target) and calls ``<name>_step``, ``<name>_rhs`` and ``<name>_law`` through the
AAPCS hard-float ABI on realistic inputs (:func:`darcgen.build.driver.sample_inputs`). A code
hook records every executed instruction; capstone classifies it and the target's cycle model
prices it. The same model, applied once to every instruction of the disassembly along the call
graph of ``_step`` (loops counted once, conditional branches not taken, both arms of an ``if``
counted), gives the static estimate beside it.

Cycle models (:data:`TARGETS`)
------------------------------
``cortex-m4f``
    The Cortex-M4 Technical Reference Manual (ARM DDI 0439B), Table 3-1 (processor instruction
    timings) and Table 7-1 (FPU instruction timings): data processing, IT, MUL/MLA 1; LDR 2,
    STR 1 (the TRM: "STR Rx,[Ry,#imm] is always one cycle"); LDM/STM/PUSH/POP/LDRD/STRD 1 + N
    words, VLDM/VSTM/VPUSH/VPOP 1 + N words; VADD/VSUB/VMUL/VNMUL/VCMP/VMOV/VMRS 1 (a VMOV
    between two core registers and a D register 2); VMLA/VMLS/VFMA 3; VDIV.F32 and
    VSQRT.F32 14; VLDR/VSTR 2; SDIV/UDIV 12 (their worst case, 2 .. 12). A taken branch
    costs 1 + P, P the pipeline refill, which the TRM gives as 1 .. 3 cycles; the model takes
    2. A conditional instruction that fails its condition (inside an IT block) costs 1.
``cortex-m7``
    ARM publishes no per-instruction timing table for the Cortex-M7 (its TRM, ARM DDI 0489,
    describes the dual-issue six-stage pipeline, the 64-bit TCM and AXI interfaces and the
    branch predictor, but gives no counts; independent measurements on an STM32H7 are at
    quinapalus.com, "Cortex-M7 instruction cycle counts"). The model is therefore an
    assumption, single-issue, and differs from the M4's only where that description makes
    the M4's numbers plainly wrong: loads (LDR, VLDR) and VSTR 1 (a TCM or cache hit, the
    load pipelined), and a taken branch 1 + 1 (the branch target cache predicts it). Every
    other class, VDIV.F32/VSQRT.F32 14 among them, is priced as on the M4.

Limits (both models): no wait states and no cache misses (code and data in zero-wait-state
memory or TCM), no pipelining of neighbouring loads and stores (the M4 TRM allows it, so its
loads may cost less), no result-latency stalls, no dual issue on the M7 (which can pair
instructions, so its real count may be lower), no branch mispredictions (about 8 cycles each
on an M7) and no interrupt entry and exit (12 cycles each on either core, more with FP state
stacking). The static estimate counts every loop once, so it falls short of the measurement
by the loops' repeated rounds.
"""

from __future__ import annotations

import re
import shlex
import shutil
import struct
import tempfile
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..discretization import check_method, discretization
from ..exceptions import CompilerError, DarcgenError
from ..shape import Shape
from .compiler import FLOAT_FLAGS, STRICT_FLAGS, run_compiler, write_sources
from .driver import Case, sample_inputs

if TYPE_CHECKING:  # unicorn is imported where it runs: darcgen works without it
    from unicorn import Uc

#: The cross compiler (Debian: gcc-arm-none-eabi).
ARM_CC = "arm-none-eabi-gcc"
#: Flags of every target build besides its CPU flags: the C backend's strict set (which keeps
#: -ffp-contract=off), the float build's, and what a bare-metal link and the stack report need.
COMMON_FLAGS: tuple[str, ...] = (
    *STRICT_FLAGS, *FLOAT_FLAGS, "-O2", "-ffreestanding", "-fstack-usage",
)  # fmt: skip
#: The C step of each sampled-step method (discretization.METHODS), as a key of
#: :attr:`Footprint.calls`; with ``_compensated`` appended, the step a float firmware calls
#: (contract.md: the compensated sum of method.md section 12, which the simulations run).
STEP_CALLS = {"exact": "step", "rk4": "step_rk4"}
COMPENSATED = "_compensated"

#: Where the linked code starts, and the emulator's data and stack memory.
CODE_BASE = 0x0001_0000
DATA_BASE = 0x2000_0000
DATA_SIZE = 0x0004_0000
#: A return address outside the code: reaching it ends the call.
RETURN = 0x0000_1000
#: The emulated stack is painted with this byte, so the deepest write can be read off.
_PAINT = 0xA5


@dataclass(frozen=True)
class Target:
    """A Cortex-M core: compiler flags, unicorn CPU model, and cycle model.

    Attributes
    ----------
    name
        Key in :data:`TARGETS`.
    cpu_flags
        ``-mcpu``, ``-mthumb``, ``-mfpu`` and ``-mfloat-abi`` of the build.
    cpu_model
        Name of the ``UC_CPU_ARM_*`` constant of unicorn.
    cycles
        Instruction class -> cycles (a multiple-register transfer adds ``per_word`` per word).
    refill
        Extra cycles of a taken branch (pipeline refill).
    clock_hz
        A typical core clock of parts with this core, for the time of a call.
    """

    name: str
    cpu_flags: tuple[str, ...]
    cpu_model: str
    cycles: Mapping[str, int]
    refill: int
    clock_hz: float

    @property
    def flags(self) -> tuple[str, ...]:
        """Every compiler flag of this target's build."""
        return (*self.cpu_flags, *COMMON_FLAGS)


_M4 = {
    "alu": 1, "mul": 1, "div": 12, "load": 2, "store": 1, "multi": 1, "per_word": 1,
    "branch": 1, "fp": 1, "fp_mac": 3, "fp_div": 14, "fp_load": 2, "fp_store": 2,
    "fp_multi": 1, "fp_move2": 2, "skipped": 1,
}  # fmt: skip
_M7 = {**_M4, "load": 1, "fp_load": 1, "fp_store": 1}

#: The targets, by name.
TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("cortex-m4f", ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                              "-mfloat-abi=hard"), "UC_CPU_ARM_CORTEX_M4", _M4, 2, 168e6),
        Target("cortex-m7", ("-mcpu=cortex-m7", "-mthumb", "-mfpu=fpv5-sp-d16",
                             "-mfloat-abi=hard"), "UC_CPU_ARM_CORTEX_M7", _M7, 1, 400e6),
    )
}  # fmt: skip

# Instruction (capstone's name, condition stripped) -> class of the cycle model.
_CLASS = {
    **dict.fromkeys(("mul", "mla", "mls", "smull", "umull", "smlal", "umlal"), "mul"),
    **dict.fromkeys(("sdiv", "udiv"), "div"),
    **dict.fromkeys(("ldr", "ldrb", "ldrh", "ldrsb", "ldrsh", "ldrex"), "load"),
    **dict.fromkeys(("str", "strb", "strh", "strex"), "store"),
    **dict.fromkeys(("ldrd", "strd", "ldm", "ldmdb", "stm", "stmdb", "push", "pop"), "multi"),
    **dict.fromkeys(("b", "bl", "bx", "blx", "cbz", "cbnz", "tbb", "tbh"), "branch"),
    **dict.fromkeys(("vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms"),
                    "fp_mac"),
    **dict.fromkeys(("vdiv", "vsqrt"), "fp_div"),
    "vldr": "fp_load", "vstr": "fp_store",
    **dict.fromkeys(("vldmia", "vldmdb", "vstmia", "vstmdb", "vpush", "vpop"), "fp_multi"),
}  # fmt: skip


class EmulatorError(DarcgenError, RuntimeError):
    """The emulated call faulted or did not return (the message says where)."""


@dataclass(frozen=True)
class Instruction:
    """One decoded instruction and its price in the cycle model."""

    address: int
    size: int
    text: str
    cls: str
    cost: int  # cycles when executed (a branch: when not taken)
    branch: bool  # it may transfer control (B, BL, BX, CBZ, POP {.., pc}, ...)
    call: bool  # BL or BLX
    conditional: bool  # a B<cond>, or an instruction inside an IT block
    target: int | None  # a direct branch's destination


@dataclass(frozen=True)
class Image:
    """A linked ELF: its functions, their code decoded and priced for one target."""

    target: Target
    segments: tuple[tuple[int, bytes], ...]
    functions: dict[str, tuple[int, int]]  # name -> (start address, size)
    code: dict[int, Instruction]

    def function_at(self, address: int) -> str | None:
        """Name of the function that starts at ``address``."""
        return next((n for n, (a, _) in self.functions.items() if a == address), None)

    def body(self, fn: str) -> list[Instruction]:
        """The instructions of ``fn`` in address order (literal pools left out)."""
        start, size = self.functions[fn]
        return [i for a, i in sorted(self.code.items()) if start <= a < start + size]

    def calls(self, fn: str) -> list[tuple[str, bool]]:
        """(callee, is a tail call) for every direct call site of ``fn``."""
        out = []
        for insn in self.body(fn):
            callee = self.function_at(insn.target) if insn.target is not None else None
            if callee is not None and callee != fn:
                out.append((callee, not insn.call))
        return out


@dataclass(frozen=True)
class Execution:
    """One emulated call.

    Attributes
    ----------
    instructions
        Instructions executed, the final return included.
    cycles
        Their price in the target's cycle model.
    cycles_static
        The static estimate of the same call (:func:`static_cycles`).
    mix
        Class -> instructions executed.
    outputs
        The array arguments after the call, in argument order, then the float result (s0)
        or the int result (r0) when asked for.
    stack
        Bytes of stack the call wrote (deepest painted byte overwritten).
    """

    instructions: int
    cycles: int
    cycles_static: int
    mix: dict[str, int]
    outputs: tuple[np.ndarray | float, ...]
    stack: int


@dataclass(frozen=True)
class Out:
    """An output array argument of ``size`` floats."""

    size: int


@dataclass(frozen=True)
class Footprint:
    """The float controller on one target.

    Attributes
    ----------
    target, flags
        Target name and every compiler flag of the build.
    function
        The step the figures below are of: ``<name>_step`` (method "exact") or
        ``<name>_step_rk4`` ("rk4"), or with ``compensated`` their ``_compensated`` forms,
        the ones a float firmware of that method calls every sample.
    text, rodata, data, bss
        Section sizes of the controller's object file in bytes (data and bss are 0: the
        generated C has no globals).
    stack_chain
        (function, frame bytes from -fstack-usage) along the deepest call chain of
        ``function``.
    cycles_measured, instructions_executed
        One call of ``function`` executed in the emulator.
    cycles_static
        The cycle model over the disassembly along the call graph of ``function``.
    calls
        ``"step"`` (the exact step, with the discretization of P at the case's dt),
        ``"step_compensated"``, ``"step_rk4"``, ``"step_rk4_compensated"`` (from xc = 0),
        ``"rhs"``, ``"law"`` -> their :class:`Execution`.
    """

    target: str
    flags: tuple[str, ...]
    function: str
    text: int
    rodata: int
    data: int
    bss: int
    stack_chain: tuple[tuple[str, int], ...]
    cycles_measured: int
    instructions_executed: int
    cycles_static: int
    calls: dict[str, Execution]

    @property
    def stack(self) -> int:
        """Worst stack depth of a ``_step`` call in bytes (sum of the chain's frames)."""
        return sum(nbytes for _, nbytes in self.stack_chain)

    def seconds(self, clock_hz: float | None = None) -> float:
        """Time of one measured ``_step`` at ``clock_hz`` (default: the target's clock)."""
        return self.cycles_measured / (clock_hz or TARGETS[self.target].clock_hz)


def parse_stack_usage(su: str) -> dict[str, int]:
    """``file.c:12:6:fn<TAB>bytes<TAB>static`` lines of ``-fstack-usage`` -> {fn: bytes}."""
    out = {}
    for line in su.splitlines():
        if line.strip():
            where, nbytes, _kind = line.split("\t")
            out[where.rsplit(":", 1)[1]] = int(nbytes)
    return out


def find_arm_cc() -> str | None:
    """Path of arm-none-eabi-gcc, or None."""
    return shutil.which(ARM_CC)


def footprint(files: Mapping[str, str], name: str, shape: Shape, target: str = "cortex-m4f", *,
              P: np.ndarray | None = None, case: Case | None = None,
              workdir: str | Path | None = None, method: str = "exact",
              compensated: bool = False) -> Footprint:  # fmt: skip
    """Cross-compile the float pair ``<name>.h/.c`` of ``files``, measure and run it.

    Parameters
    ----------
    files : mapping
        File name -> text of the rendered float C pair (``render(..., float_build=True)``).
    name : str
        The pair's C prefix.
    shape : Shape
        Its shape (the sizes of x, yr, q, z).
    target : str
        A key of :data:`TARGETS`.
    P, case : optional
        The parameter vector and the evaluation point, given together; by default those of
        ``sample_inputs(shape, 1)``.
    workdir : path, optional
        Where the sources, objects and the ELF are written (default: a temporary directory,
        removed afterwards).
    method : str
        The sampled-step method whose C step the summary figures are of (:data:`STEP_CALLS`;
        every call is executed either way).
    compensated : bool
        The summary figures are of that step's compensated form (what float firmware calls).

    Returns
    -------
    Footprint

    Raises
    ------
    CompilerError
        The toolchain is missing or rejected the code.
    EmulatorError
        A call faulted in the emulator.
    ParameterError
        ``method`` is not a sampled-step method.
    """
    tgt = _target(target)
    measured = STEP_CALLS[check_method(method)] + (COMPENSATED if compensated else "")
    if P is None or case is None:
        P, (case,) = sample_inputs(shape, 1)
    if workdir is None:
        with tempfile.TemporaryDirectory(prefix="darcgen-footprint-") as tmp:
            return footprint(files, name, shape, target, P=P, case=case, workdir=tmp,
                             method=method, compensated=compensated)
    work = Path(workdir)
    obj = compile_object(files, f"{name}.c", tgt, work)
    image = link(tgt, [obj], f"{name}_step", work)
    frames = parse_stack_usage(obj.with_suffix(".su").read_text())
    p, x, yr = (np.asarray(v, np.float32) for v in (P, case.x, case.yr))
    q = np.asarray(case.q, np.float32) if shape.nq else None
    common = (p, x, float(case.y), yr, q)
    D = prepared(image, name, p, discretization(shape, P, float(case.dt)))
    xc = np.zeros(shape.nx, np.float32)  # the compensation, zeroed before the first sample
    calls = {
        "step": execute(image, f"{name}_step", [p, D, *common[1:], Out(1)]),
        "step_compensated": execute(image, f"{name}_step_compensated",
                                    [p, D, common[1], xc, *common[2:], Out(1)]),
        "step_rk4": execute(image, f"{name}_step_rk4", [*common, float(case.dt), Out(1)]),
        "step_rk4_compensated": execute(image, f"{name}_step_rk4_compensated",
                                        [p, common[1], xc, *common[2:], float(case.dt),
                                         Out(1)]),  # fmt: skip
        "rhs": execute(image, f"{name}_rhs", [*common, *map(Out, (shape.nx, 1, shape.nsteps))]),
        "law": execute(image, f"{name}_law", list(common), returns_float=True),
    }
    step = calls[measured]
    return Footprint(
        target=tgt.name, flags=tgt.flags, function=f"{name}_{measured}", **section_sizes(obj),
        stack_chain=stack_chain(image, frames, f"{name}_{measured}"),
        cycles_measured=step.cycles, instructions_executed=step.instructions,
        cycles_static=step.cycles_static, calls=calls,
    )  # fmt: skip


def prepared(image: Image, name: str, P: np.ndarray, D: np.ndarray) -> np.ndarray:
    """D (darcgen.discretization's part) completed by the image's ``<name>_prepare``, float32."""
    size = int(execute(image, f"{name}_discrete_size", [], returns_int=True).outputs[-1])
    full = np.zeros(size, np.float32)
    full[: len(D)] = D
    return np.asarray(execute(image, f"{name}_prepare", [P, full]).outputs[1])


def compile_object(files: Mapping[str, str], source: str, target: Target, work: Path) -> Path:
    """Write ``files`` into ``work`` and compile ``source`` of them for ``target``.

    Raises
    ------
    CompilerError
        arm-none-eabi-gcc is missing or rejected the code.
    """
    cc = find_arm_cc()
    if cc is None:
        raise CompilerError(f"{ARM_CC} is needed (Debian: gcc-arm-none-eabi)")
    write_sources(files, work)
    obj = work / f"{Path(source).stem}.{target.name}.o"
    run_compiler(shlex.quote(cc), [*target.flags, "-c", source, "-o", obj.name], work, source)
    return obj


def link(target: Target, objects: Sequence[Path], entry: str, work: Path) -> Image:
    """Link ``objects`` without a C library at :data:`CODE_BASE` and decode the result.

    Raises
    ------
    CompilerError
        The link failed (e.g. the code calls a library function).
    """
    elf = work / f"{entry}.{target.name}.elf"
    run_compiler(shlex.quote(str(find_arm_cc())),
                 [*target.cpu_flags, "-nostdlib", "-ffreestanding", f"-Wl,-Ttext={CODE_BASE:#x}",
                  f"-Wl,-e,{entry}", "-o", elf.name, *(o.name for o in objects), "-lgcc"],
                 work, f"the link of {entry}")  # fmt: skip
    return load_image(elf, target)


def load_image(elf: Path, target: Target) -> Image:
    """Read the loadable segments and the functions of ``elf``; decode every code range
    (the ARM mapping symbols ``$t``/``$d`` tell code from literal pools)."""
    from elftools.elf.elffile import ELFFile
    from elftools.elf.sections import SymbolTableSection

    with elf.open("rb") as fh:
        ef = ELFFile(fh)
        segments = tuple((s["p_paddr"], s.data()) for s in ef.iter_segments()
                         if s["p_type"] == "PT_LOAD" and s["p_filesz"])  # fmt: skip
        symtab = ef.get_section_by_name(".symtab")
        if not isinstance(symtab, SymbolTableSection):
            raise CompilerError(f"{elf.name} has no symbol table")
        symbols = list(symtab.iter_symbols())
    functions = {s.name: (s["st_value"] & ~1, s["st_size"]) for s in symbols
                 if s["st_info"]["type"] == "STT_FUNC" and s["st_size"]}  # fmt: skip
    marks = sorted((s["st_value"], s.name[1]) for s in symbols if s.name in ("$t", "$d"))
    end = max(a + n for a, n in functions.values())
    code: dict[int, Instruction] = {}
    for (start, kind), (stop, _) in zip(marks, [*marks[1:], (end, "")], strict=True):
        if kind == "t":
            code.update(_decode(segments, start, stop, target))
    return Image(target, segments, functions, code)


def _decode(segments: Sequence[tuple[int, bytes]], start: int, stop: int,
            target: Target) -> dict[int, Instruction]:  # fmt: skip
    import capstone
    from capstone import arm_const

    md = capstone.Cs(capstone.CS_ARCH_ARM, capstone.CS_MODE_THUMB | capstone.CS_MODE_MCLASS)
    md.detail = True
    base, blob = next((a, b) for a, b in segments if a <= start < a + len(b))
    out = {}
    for insn in md.disasm(blob[start - base : stop - base], start):
        name = {"fconsts": "vmov", "fmstat": "vmrs"}.get(insn.insn_name(), insn.insn_name())
        regs = [insn.reg_name(op.reg) for op in insn.operands if op.type == arm_const.ARM_OP_REG]
        cls = _CLASS.get(name) or ("fp" if name.startswith("v") else "alu")
        cost = target.cycles[cls]
        if cls in ("multi", "fp_multi"):
            listed = regs[1:] if name not in ("push", "pop", "vpush", "vpop") else regs
            words = 2 if name in ("ldrd", "strd") else sum(2 if r.startswith("d") else 1
                                                              for r in listed)  # fmt: skip
            cost += target.cycles["per_word"] * words
        elif name == "vmov" and sum(r.startswith("r") for r in regs) == 2:
            cost = target.cycles["fp_move2"]
        # a return or jump by a load into pc: POP {.., pc}, LDM .., {.., pc}, LDR pc, [sp], #4
        writes_pc = name in ("pop", "ldm", "ldr") and "pc" in regs
        imm = [op.imm for op in insn.operands if op.type == arm_const.ARM_OP_IMM]
        out[insn.address] = Instruction(
            address=insn.address, size=insn.size, text=f"{insn.mnemonic} {insn.op_str}",
            cls=cls, cost=cost, branch=cls == "branch" or writes_pc, call=name in ("bl", "blx"),
            conditional=name != "it" and insn.cc not in (arm_const.ARM_CC_AL,
                                                         arm_const.ARM_CC_INVALID),
            target=imm[-1] if cls == "branch" and name in ("b", "bl", "cbz", "cbnz") else None,
        )  # fmt: skip
    return out


def execute(image: Image, fn: str, args: Sequence[np.ndarray | float | Out | None],
            returns_float: bool = False, limit: int = 10_000_000, *,
            returns_int: bool = False) -> Execution:  # fmt: skip
    """Call ``fn`` of ``image`` in the emulator with ``args`` and price what it executed.

    Parameters
    ----------
    image : Image
        From :func:`link`.
    fn : str
        The function's symbol.
    args : sequence
        Its arguments, passed by the AAPCS hard-float ABI: an array (as float32, copied into
        emulated memory), an :class:`Out` (zeroed memory) or None (a NULL pointer) is a
        pointer, in r0 .. r3 and then on the stack; a float goes in s0 .. s15.
    returns_float : bool
        Append the float result (s0) to the outputs.
    returns_int : bool
        Append the int result (r0) to the outputs.
    limit : int
        Most instructions the call may execute.

    Returns
    -------
    Execution

    Raises
    ------
    EmulatorError
        The call faulted, ran into undecoded bytes or did not return within ``limit``
        instructions.
    """
    from unicorn import UC_ARCH_ARM, UC_HOOK_CODE, UC_MODE_MCLASS, UC_MODE_THUMB, Uc, UcError
    from unicorn import arm_const as uc_arm

    uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
    uc.ctl_set_cpu_model(getattr(uc_arm, image.target.cpu_model))
    top = max(a + len(b) for a, b in image.segments)
    uc.mem_map(0, -(-top // 0x1000) * 0x1000)  # from 0: RETURN lies below the code
    for address, blob in image.segments:
        uc.mem_write(address, blob)
    uc.mem_map(DATA_BASE, DATA_SIZE)
    buffers, (free, stack_top) = _pass_arguments(uc, args)
    trace: list[int] = []
    uc.hook_add(UC_HOOK_CODE, lambda _uc, address, _size, _data: trace.append(address))
    start = image.functions[fn][0]
    try:
        uc.emu_start(start | 1, RETURN, count=limit)
    except UcError as exc:
        where = trace[-1] if trace else start
        raise EmulatorError(f"{fn} faulted in the emulator at {where:#x}: {exc}") from exc
    if uc.reg_read(uc_arm.UC_ARM_REG_PC) != RETURN:
        raise EmulatorError(f"{fn} did not return within {limit} instructions")
    cycles, mix = _price(image, trace)
    outputs: list[np.ndarray | float] = [
        np.frombuffer(bytes(uc.mem_read(a, 4 * n)), np.float32).copy() for a, n in buffers
    ]
    if returns_float:
        outputs.append(_bits_float(uc.reg_read(uc_arm.UC_ARM_REG_S0)))
    if returns_int:
        outputs.append(float(np.int32(np.uint32(uc.reg_read(uc_arm.UC_ARM_REG_R0)))))
    painted = bytes(uc.mem_read(free, stack_top - free))
    untouched = len(painted) - len(painted.lstrip(bytes([_PAINT])))
    return Execution(sum(mix.values()), cycles, static_cycles(image, fn), dict(mix),
                     tuple(outputs), stack_top - free - untouched)  # fmt: skip


def _pass_arguments(uc: Uc, args: Sequence[np.ndarray | float | Out | None]
                    ) -> tuple[list[tuple[int, int]], tuple[int, int]]:  # fmt: skip
    """Copy ``args`` into the data memory, set the argument registers, SP and LR, and paint
    the stack; (address, size) of every array, and the (bottom, top) of the stack."""
    from unicorn import arm_const as uc_arm

    free, pointers, floats = DATA_BASE, list[int](), list[float]()
    buffers: list[tuple[int, int]] = []
    for arg in args:
        if isinstance(arg, float):
            floats.append(arg)
        elif arg is None:
            pointers.append(0)
        else:
            data = np.zeros(arg.size, np.float32) if isinstance(arg, Out) else arg
            data = np.asarray(data, np.float32)
            uc.mem_write(free, data.tobytes())
            pointers.append(free)
            buffers.append((free, data.size))
            free += -(-max(data.nbytes, 4) // 8) * 8
    on_stack = pointers[4:]
    stack_top = DATA_BASE + DATA_SIZE - 8 * (-(-len(on_stack) // 2))  # 8-byte aligned
    uc.mem_write(free, bytes([_PAINT]) * (stack_top - free))
    uc.mem_write(stack_top, struct.pack(f"<{len(on_stack)}I", *on_stack))
    for i, pointer in enumerate(pointers[:4]):
        uc.reg_write(getattr(uc_arm, f"UC_ARM_REG_R{i}"), pointer)
    for i, real in enumerate(floats):
        uc.reg_write(getattr(uc_arm, f"UC_ARM_REG_S{i}"), _float_bits(real))
    uc.reg_write(uc_arm.UC_ARM_REG_SP, stack_top)
    uc.reg_write(uc_arm.UC_ARM_REG_LR, RETURN | 1)
    return buffers, (free, stack_top)


def _price(image: Image, trace: Sequence[int]) -> tuple[int, Counter[str]]:
    """Cycles of an executed trace, and its instructions per class.

    unicorn reports no instruction that fails its condition inside an IT block, so a gap in
    the trace after an instruction that is not a branch is such instructions: each costs
    ``skipped``. A branch that transferred control pays the refill.
    """
    cycles, mix, table = 0, Counter[str](), image.target.cycles
    for address, following in zip(trace, [*trace[1:], RETURN], strict=True):
        insn = image.code.get(address)
        if insn is None:
            raise EmulatorError(f"executed {address:#x}, which is not decoded code")
        taken = following != address + insn.size
        mix[insn.cls] += 1
        cycles += insn.cost + (image.target.refill if taken and insn.branch else 0)
        gap = address + insn.size
        while taken and not insn.branch and gap < following:
            skipped = image.code.get(gap)
            if skipped is None or not skipped.conditional:
                raise EmulatorError(f"the trace jumps from {address:#x} to {following:#x}")
            mix["skipped"] += 1
            cycles += table["skipped"]
            gap += skipped.size
    return cycles, mix


def static_cycles(image: Image, fn: str) -> int:
    """The cycle model over the disassembly of ``fn`` and, per call site, of what it calls:
    every instruction once, a conditional branch not taken, an unconditional one taken."""
    own = sum(i.cost + (image.target.refill if i.branch and not i.conditional else 0)
              for i in image.body(fn))  # fmt: skip
    return own + sum(static_cycles(image, callee) for callee, _ in image.calls(fn))


def stack_chain(image: Image, frames: Mapping[str, int], fn: str) -> tuple[tuple[str, int], ...]:
    """The deepest chain of frames from ``fn`` down its call graph (a tail call replaces the
    caller's frame, so it does not add to it).

    Raises
    ------
    DarcgenError
        A function on the graph has no -fstack-usage entry.
    """
    # gcc's report names a clone without its symbol's numbers: ``f.isra`` for ``f.isra.0``,
    # ``f.constprop.isra`` for ``f.constprop.0.isra.0`` (a part of a chunked design's rhs)
    frame = frames.get(fn, frames.get(re.sub(r"\.\d+", "", fn)))
    if frame is None:
        raise DarcgenError(f"no -fstack-usage entry for {fn}")
    best: tuple[tuple[str, int], ...] = ((fn, frame),)
    for callee, tail in image.calls(fn):
        below = stack_chain(image, frames, callee)
        chain = below if tail else ((fn, frame), *below)
        if sum(b for _, b in chain) > sum(b for _, b in best):
            best = chain
    return best


def section_sizes(obj: Path) -> dict[str, int]:
    """Bytes of .text, .rodata, .data and .bss (each with its -f*-sections variants)."""
    from elftools.elf.constants import SH_FLAGS
    from elftools.elf.elffile import ELFFile

    sizes = dict.fromkeys(("text", "rodata", "data", "bss"), 0)
    with obj.open("rb") as fh:
        for sec in ELFFile(fh).iter_sections():
            kind = sec.name.lstrip(".").split(".")[0]
            if sec["sh_flags"] & SH_FLAGS.SHF_ALLOC and kind in sizes:
                sizes[kind] += sec["sh_size"]
    return sizes


def _target(name: str) -> Target:
    if name not in TARGETS:
        raise DarcgenError(f"unknown target {name!r}; expected one of {', '.join(TARGETS)}")
    return TARGETS[name]


def _float_bits(value: float) -> int:
    return struct.unpack("<I", struct.pack("<f", value))[0]


def _bits_float(bits: int) -> float:
    return struct.unpack("<f", struct.pack("<I", bits & 0xFFFFFFFF))[0]

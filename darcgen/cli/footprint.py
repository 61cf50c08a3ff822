"""``darcgen footprint``: what one sample's step of the float C costs on a Cortex-M core.

The design comes from a case file (its P, its ``[simulation].step_method``, and its
``[firmware]`` table, which turns the report into a pass or a fail) or from the shape flags
(well-scaled sample inputs, the exact ``_step``). The float pair is cross-compiled and the step
executed in the emulator (:mod:`darcgen.build.footprint`). For a case, the step measured is
the one its simulations run (``_step_rk4_compensated`` for "rk4", ``_step_compensated`` for
"exact": the compensated sums of method.md section 12, which contract.md tells float firmware
to call): the C a firmware must call to get the results the case reports. The plain steps'
cycles are printed beside it.
"""

from __future__ import annotations

import argparse
import importlib.util
from dataclasses import replace

import numpy as np

from ..build.driver import sample_inputs
from ..build.footprint import TARGETS, Footprint, find_arm_cc, footprint
from ..design import derive
from ..emit import render
from ..exceptions import CompilerError, UsageError
from ..shape import Shape
from .shape_flags import add_shape_flags, given_shape_flags, shape_from, zero_from
from .simulation_flags import SIMULATION_FLAGS, add_simulation_flags, simulation_overrides

#: Python modules the measurement needs, and the package that provides each.
MODULES = {"unicorn": "unicorn", "capstone": "capstone", "elftools": "pyelftools"}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("case", metavar="CASE", nargs="?",
                        help="case file (TOML); its [firmware] table makes it a pass/fail check")
    add_shape_flags(parser, required=False)
    parser.add_argument("--target", choices=list(TARGETS),
                        help="core (default [firmware].target, else cortex-m4f)")  # fmt: skip
    add_simulation_flags(parser)


def run(options: argparse.Namespace) -> int:
    _check_tools()
    if options.case is not None:
        return _run_case(options)
    given = simulation_overrides(options)
    if given:
        raise UsageError(f"{SIMULATION_FLAGS[next(iter(given))][0]} belongs to a case's sampled "
                         "loop: give the case file whose loop it changes")
    shape = shape_from(options)
    target = options.target or "cortex-m4f"
    fp = _measure(shape, f"darc_{shape.tag}_float", target, None, None, zero_from(options))
    _print(f"darc_{shape.tag}_float", fp, TARGETS[target].clock_hz)
    return 0


def _run_case(options: argparse.Namespace) -> int:
    from .common import load_model

    given = given_shape_flags(options)
    if given:  # the case fixes its design; a flag beside it was measured as if left out
        raise UsageError(f"give a case file or the shape flags, not both ({', '.join(given)})")
    model = load_model(options)
    firmware = model.case.firmware
    target = options.target or (firmware.target if firmware else "cortex-m4f")
    if firmware is not None and target != firmware.target:
        firmware = replace(firmware, target=target, clock_hz=TARGETS[target].clock_hz)
    name = f"{model.case.name}_float"
    sim = model.simulation()
    if sim.ts <= 0:  # a continuous-time case: no sample for a firmware step to fill
        raise model.case.error("[simulation].ts", "footprint measures one sample of the "
                               "firmware's step: give its sampling period ts")
    fp = _measure(model.shape, name, target, model.P, sim.update, model.case.zero,
                  sim.step_method, compensated=True)  # fmt: skip
    clock = firmware.clock_hz if firmware else TARGETS[target].clock_hz
    _print(name, fp, clock)
    print(f"  the case's [simulation].step_method is {sim.step_method!r}: float firmware calls "
          f"{fp.function}, the compensated step its simulations run (contract.md)")
    if firmware is None:
        return 0
    budget = firmware.budget_cycles
    shared = f", shared by {firmware.multirate} steps" if firmware.multirate > 1 else ""
    why = (f"{firmware.budget * 100:g}% of Ts = {firmware.ts_seconds * 1e6:g} us{shared} at "
           f"{clock / 1e6:g} MHz, {target}")
    if fp.cycles_measured > budget:
        print(f"does not fit: {fp.cycles_measured} cycles > budget {budget:.0f} cycles ({why})")
        return 1
    print(f"fits: {fp.cycles_measured} cycles <= budget {budget:.0f} cycles ({why})")
    return 0


def _check_tools() -> None:
    """One error naming what to install, before anything is derived."""
    if find_arm_cc() is None:
        raise CompilerError("footprint needs arm-none-eabi-gcc: install it (Debian: apt-get "
                         "install gcc-arm-none-eabi)")  # fmt: skip
    missing = [pkg for module, pkg in MODULES.items() if importlib.util.find_spec(module) is None]
    if missing:  # the extra's bounds: capstone 6 renames the constants the cycle model uses
        raise CompilerError(f"footprint needs {', '.join(missing)}: "
                            "pip install 'darcgen[firmware]'")


def _measure(shape: Shape, name: str, target: str, P: np.ndarray | None,
             ts: float | None, zero: tuple[str, ...] = (), method: str = "exact",
             compensated: bool = False) -> Footprint:  # fmt: skip
    """The float pair of ``shape`` (its law with the gains ``zero`` fixed at 0) on
    ``target``, its step of ``method`` (``compensated``: its compensated form) summarized: at
    the case's P and one sample step of Ts (internal units), else at sample inputs with those
    gains 0."""
    files = render(derive(shape, zero=zero), name, "c", float_build=True)
    sample_P, (case,) = sample_inputs(shape, 1)
    if P is None or ts is None:
        for key in zero:
            sample_P[shape.param_slices[key]] = 0.0
        return footprint(files, name, shape, target, P=sample_P, case=case, method=method,
                         compensated=compensated)  # fmt: skip
    return footprint(files, name, shape, target, P=P, case=replace(case, dt=ts), method=method,
                     compensated=compensated)  # fmt: skip


def _print(name: str, fp: Footprint, clock_hz: float) -> None:
    chain = " -> ".join(f"{fn} {nbytes} B" for fn, nbytes in fp.stack_chain)
    step = fp.function.removeprefix(name)
    print(f"{name} on {fp.target} (float build, -O2):")
    print(f"  .text {fp.text} B, .rodata {fp.rodata} B")
    print(f"  stack of {step}: {fp.stack} B ({chain})")
    print(f"  cycles of one {step}: {fp.cycles_measured} measured (emulated, "
          f"{fp.instructions_executed} instructions), {fp.cycles_static} static "
          "(each instruction once)")
    print(f"  {fp.cycles_measured / clock_hz * 1e6:.2f} us per call at {clock_hz / 1e6:g} MHz")
    others = ", ".join(f"_{key} {fp.calls[key].cycles}" for key in
                       ("step", "step_compensated", "step_rk4", "step_rk4_compensated"))
    print(f"  every step, cycles measured: {others} (the _compensated ones sum the update by "
          "Kahan's method, contract.md)")

"""Cross-compiling a generated float C pair for a Cortex-M4F and reading its footprint.

The float build exists for microcontrollers with a single-precision FPU; compiling it with
``arm-none-eabi-gcc`` proves it builds there (no double promotion, no library calls) and gives
the two numbers firmware budgets care about: code size (.text) and stack depth, from
``-fstack-usage`` (per function) along the call chains of ``<name>_step`` and
``<name>_step_compensated`` (-> ``<name>_rhs``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from ..exceptions import CompilerError
from .compiler import ARM_FLAGS, run_compiler, write_sources

ARM_CC = "arm-none-eabi-gcc"
ARM_SIZE = "arm-none-eabi-size"


@dataclass(frozen=True)
class Footprint:
    """Sizes of one cross-compiled object file.

    Attributes
    ----------
    text, data, bss
        Section sizes in bytes (``arm-none-eabi-size``).
    stack
        Function -> bytes of its own frame (``-fstack-usage``).
    """

    text: int
    data: int
    bss: int
    stack: dict[str, int]

    def chain(self, name: str) -> int:
        """Worst stack depth of a ``<name>_step`` or ``<name>_step_compensated`` call: the
        fused step's frame (it calls nothing that needs one), or the compensated step's frame,
        the exact update's (when the compiler did not inline them) and ``<name>_rhs``'s."""
        frame = self.stack.get
        fused = self.stack[f"{name}_step"]
        compensated = (frame(f"{name}_step_compensated", 0) + frame(f"{name}_increment_exact", 0)
                       + self.stack[f"{name}_rhs"])  # fmt: skip
        return max(fused, compensated)


def find_arm() -> tuple[str, str] | None:
    """(compiler, size tool) paths, or None when the ARM toolchain is not installed."""
    cc, size = shutil.which(ARM_CC), shutil.which(ARM_SIZE)
    return (cc, size) if cc and size else None


def cross_compile(files: Mapping[str, str], name: str,
                  workdir: str | os.PathLike[str]) -> Footprint:  # fmt: skip
    """Compile ``<name>.c`` of ``files`` for a Cortex-M4F (-O2) and measure it.

    Raises
    ------
    CompilerError
        The toolchain is missing or rejected the code.
    """
    tools = find_arm()
    if tools is None:
        raise CompilerError(f"{ARM_CC} and {ARM_SIZE} are needed (Debian: gcc-arm-none-eabi)")
    cc, size = tools
    work = write_sources(files, workdir)
    obj = f"{name}.o"
    run_compiler(cc, [*ARM_FLAGS, "-c", f"{name}.c", "-o", obj], work, f"{name}.c")
    text, data, bss = (int(v) for v in _run([size, obj], work).splitlines()[1].split()[:3])
    return Footprint(text, data, bss, parse_stack_usage((work / f"{name}.su").read_text()))


def parse_stack_usage(su: str) -> dict[str, int]:
    """``file.c:12:6:fn<TAB>bytes<TAB>static`` lines -> {fn: bytes}."""
    out = {}
    for line in su.splitlines():
        if line.strip():
            where, nbytes, _kind = line.split("\t")
            out[where.rsplit(":", 1)[1]] = int(nbytes)
    return out


def _run(cmd: list[str], cwd: Path) -> str:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        head = "\n".join(proc.stderr.splitlines()[:5])
        raise CompilerError(f"{' '.join(cmd)} failed:\n{head}")
    return proc.stdout

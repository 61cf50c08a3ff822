"""The design-shape flags of the subcommands that derive from a shape (generate, show), apart
from the case-file helpers so that neither loads the case workflow."""

from __future__ import annotations

import argparse

from ..certificates import ZERO_GAINS, check_zero
from ..exceptions import UsageError
from ..shape import MAX_C_BYTES, MAX_SECONDS, Shape


def add_shape_flags(parser: argparse.ArgumentParser, required: bool = True) -> None:
    """--order, --rel-degree, --dynamic-order, --disturbance-basis, --disturbance-degree,
    --zero, --force (``required``: --order and --rel-degree; else a command may take a case file
    instead)."""
    group = parser.add_argument_group("design shape (method.md)")
    group.add_argument("--order", type=int, required=required, metavar="N",
                       help="plant order n")
    group.add_argument("--rel-degree", type=int, required=required, metavar="R",
                       help="relative degree rho of the plant (1 <= rho <= n)")
    group.add_argument("--dynamic-order", type=int, metavar="K",
                       help="dynamic order k: 0 = conventional ARC, n - rho = full D-ARC "
                            "(default n - rho)")
    group.add_argument("--disturbance-basis", type=int, metavar="P",
                       help="number p of known disturbance basis signals q (default 0)")
    group.add_argument("--disturbance-degree", type=int, metavar="L",
                       help="degree l of D(s), 0 <= l <= n - 2 (only with p > 0; default 0)")
    group.add_argument("--zero", metavar="GAINS",
                       help=f"comma-separated gains fixed at 0 in the law, among "
                            f"{', '.join(ZERO_GAINS)}: their terms drop out of the program "
                            "(a shorter law; P must hold them at 0)")
    add_force_flag(group)


def zero_from(options: argparse.Namespace) -> tuple[str, ...]:
    """The gains --zero fixes at 0 (a ParameterError names one it cannot)."""
    return check_zero(name.strip() for name in (options.zero or "").split(",") if name.strip())


def add_force_flag(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """--force: derive a shape predicted to exceed the cost limits (Shape.check_cost)."""
    parser.add_argument("--force", action="store_true",
                        help=f"derive even when the predicted cost exceeds {MAX_SECONDS:.0f} s "
                             f"or {MAX_C_BYTES / 1e6:.0f} MB of C")  # fmt: skip


def directory(text: str) -> str:
    """An argparse ``type`` for --out: an empty one (an unset shell variable) is an error, not
    the default directory."""
    if not text:
        raise argparse.ArgumentTypeError("must not be empty (leave --out out for the default)")
    return text


def shape_from(options: argparse.Namespace) -> Shape:
    """The Shape the flags ask for (a ShapeError says which rule or cost limit they break; a
    UsageError that --order or --rel-degree is missing, where a case file could stand instead)."""
    n, rho = options.order, options.rel_degree
    if n is None or rho is None:
        raise UsageError("give a case file or --order and --rel-degree (the design shape)")
    k = n - rho if options.dynamic_order is None else options.dynamic_order
    shape = Shape(n, rho, k, options.disturbance_basis or 0, options.disturbance_degree or 0)
    shape.check_cost(options.force)
    return shape


def _shape_values(options: argparse.Namespace) -> dict[str, int | None]:
    """Each shape flag with its value, None when left out (the flags have no default: that is
    what tells given from not given), in the order of Shape.as_dict."""
    return {"--order": options.order, "--rel-degree": options.rel_degree,
            "--dynamic-order": options.dynamic_order,
            "--disturbance-basis": options.disturbance_basis,
            "--disturbance-degree": options.disturbance_degree}  # fmt: skip


def given_shape_flags(options: argparse.Namespace) -> list[str]:
    """The shape flags on the command line, --zero among them (a command that takes a case or
    the flags, not both, names them)."""
    flags = [flag for flag, value in _shape_values(options).items() if value is not None]
    return flags + (["--zero"] if options.zero is not None else [])


def contradictions(options: argparse.Namespace, shape: Shape, zero: tuple[str, ...]) -> list[str]:
    """The shape flags given that disagree with a case's design (``shape``, its gains ``zero``
    fixed at 0), each as ``--flag value (the case: name = value)``; flags left out agree."""
    given = _shape_values(options)
    out = [f"{flag} {value} (the case: {name} = {case_value})"
           for (flag, value), (name, case_value) in zip(given.items(), shape.as_dict().items(),
                                                        strict=True)
           if value is not None and value != case_value]  # fmt: skip
    if options.zero is not None and set(zero_from(options)) != set(zero):
        out.append(f"--zero {options.zero!r} (the case: zero = [{', '.join(zero)}])")
    return out

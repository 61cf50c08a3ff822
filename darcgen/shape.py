"""The shape of a design and the fixed layouts of contract.md (state x, signals, parameters P).

Every array darcgen produces or consumes is laid out here, once, so that the symbolic core, the
emitters, the simulator and the case files cannot disagree about an index.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

from .exceptions import ShapeError

#: Largest plant order n of a design.
MAX_ORDER = 10
#: Largest number p of disturbance basis functions (each adds n states and one parameter).
MAX_BASIS = 32

# The cost of a generation, fitted by least squares (log scale, 16 shapes n <= 7, N <= 6,
# p <= 8; worst relative error 13 %) to law operations = OPS_SCALE * OPS_PER_STEP^N * n^OPS_N *
# (1 + p)^OPS_P, then OPS_SCALE refitted (2026-12-24: the geometric mean over 9 shapes, worst
# 21 %) to the law as sigma_i and the factored kappa norm left it (method.md §3.2.1): (4,1,3)
# 1,784 (1,873 predicted), (6,2,4) 17,910 (19,087). Seconds and bytes of C are proportional to
# the law's operations, at the rates of (10,1,9) (818 s, a 60 MB .c file, measured before).
OPS_SCALE, OPS_PER_STEP, OPS_N, OPS_P = 9.8, 2.575, 1.06, 0.25


def _law_ops(n: int, nsteps: int, p: int) -> float:
    return OPS_SCALE * OPS_PER_STEP**nsteps * n**OPS_N * (1 + p) ** OPS_P


SECONDS_PER_OP = 818.0 / _law_ops(10, 10, 0)
C_BYTES_PER_OP = 60e6 / _law_ops(10, 10, 0)
#: A generation predicted to take longer (or write more C) is refused unless forced.
MAX_SECONDS = 120.0
MAX_C_BYTES = 16_000_000


@dataclass(frozen=True)
class Shape:
    """(n, rho, k, p, l) of method.md.

    n: plant order; rho: relative degree; k: dynamic order (0 = conventional ARC);
    p: number of disturbance basis functions; l: degree of D(s) (only meaningful when p > 0).
    """

    n: int
    rho: int
    k: int = 0
    p: int = 0
    l: int = 0  # noqa: E741 - the name of method.md

    def __new__(cls, *args: object, **kwargs: object) -> Shape:
        """Refuse a wrong argument list as a ShapeError (the dataclass' own would be a bare
        TypeError)."""
        names = ("n", "rho", "k", "p", "l")
        unknown = sorted(set(kwargs) - set(names))
        given = set(names[: len(args)]) | set(kwargs)
        missing = [name for name in ("n", "rho") if name not in given]
        if len(args) > len(names) or unknown or missing or len(given) < len(args) + len(kwargs):
            raise ShapeError(f"Shape takes (n, rho, k=0, p=0, l=0), got {len(args)} positional "
                             f"and the keywords {sorted(kwargs)}")  # fmt: skip
        return super().__new__(cls)

    def __reduce__(self) -> tuple[type[Shape], tuple[int, ...]]:
        return Shape, tuple(self.as_dict().values())  # pickled through __new__'s check

    def __post_init__(self) -> None:
        for name in ("n", "rho", "k", "p", "l"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise ShapeError(f"{name} must be an integer, got {value!r}")
            # a NumPy integer (an order read off an array's size) is stored as the int it is,
            # so the shape hashes, compares and prints (tags, JSON) as Shape(4, 1, 1) does
            object.__setattr__(self, name, int(value))
        n, rho, k, p, l = self.n, self.rho, self.k, self.p, self.l  # noqa: E741
        if not 1 <= n <= MAX_ORDER:
            raise ShapeError(f"order n must be in 1..{MAX_ORDER}, got n = {n}")
        if not 1 <= rho <= n:
            raise ShapeError(f"relative degree rho must be in 1..n = {n}, got rho = {rho}")
        if not 0 <= k <= n - rho:
            raise ShapeError(f"dynamic order k must be in 0..n - rho = {n - rho}, got k = {k}")
        if not 0 <= p <= MAX_BASIS:
            raise ShapeError(f"number of disturbance basis functions p must be in "
                             f"0..MAX_BASIS = {MAX_BASIS}, got p = {p}")  # fmt: skip
        if p > 0 and not 0 <= l <= n - 2:
            raise ShapeError(
                f"disturbance degree l must be in 0..n - 2 = {n - 2} when p > 0, got l = {l}"
                + (" (a disturbance model needs n >= 2)" if n < 2 else "")
            )
        if p == 0 and l != 0:
            raise ShapeError(f"disturbance degree l is only used with p > 0; got l = {l}, p = 0")

    def cost(self) -> Cost:
        """The predicted cost of deriving and rendering this shape (see OPS_SCALE)."""
        ops = _law_ops(self.n, self.nsteps, self.p)
        return Cost(round(ops), ops * SECONDS_PER_OP, round(ops * C_BYTES_PER_OP))

    def check_cost(self, force: bool = False) -> Cost:
        """The cost, or a ShapeError if it exceeds MAX_SECONDS or MAX_C_BYTES and not ``force``."""
        cost = self.cost()
        if not force and (cost.seconds > MAX_SECONDS or cost.c_bytes > MAX_C_BYTES):
            raise ShapeError(
                f"shape (n, rho, k, p, l) = {tuple(self.as_dict().values())} is predicted to cost "
                f"{cost.ops:.2g} law operations, {cost.seconds:.0f} s and {cost.c_bytes / 1e6:.1f}"
                f" MB of C, over the limits MAX_SECONDS = {MAX_SECONDS:.0f} s or MAX_C_BYTES = "
                f"{MAX_C_BYTES / 1e6:.0f} MB; lower {'k (or n)' if self.k else 'n'}, or add --force"
            )
        return cost

    # -- derived sizes (contract.md) -------------------------------------------------------------
    @property
    def m(self) -> int:
        """Numerator degree."""
        return self.n - self.rho

    @property
    def nsteps(self) -> int:
        """N = rho + k backstepping steps."""
        return self.rho + self.k

    @property
    def ntheta(self) -> int:
        return self.n + self.m + 1 + self.p

    @property
    def ib(self) -> int:
        """0-based index of b_m in theta."""
        return self.n

    @property
    def nx(self) -> int:
        return 2 * self.n + self.p * self.n + self.ntheta + self.k

    @property
    def nyr(self) -> int:
        return self.nsteps + 1

    @property
    def nq(self) -> int:
        return self.p

    @property
    def ndl(self) -> int:
        """Length of d_lambda (d_l .. d_0); zero without a disturbance model."""
        return self.l + 1 if self.p > 0 else 0

    # -- layouts ---------------------------------------------------------------------------------
    @property
    def state_slices(self) -> dict[str, slice]:
        n, p = self.n, self.p
        parts = [("eta", n), ("lambda", n), ("psi", p * n), ("theta_hat", self.ntheta)]
        return _layout(parts + [("u_chain", self.k)])

    @property
    def param_slices(self) -> dict[str, slice]:
        nt, big_n = self.ntheta, self.nsteps
        parts = [
            ("k_obs", self.n),
            ("theta_min", nt),
            ("theta_max", nt),
            ("gamma", nt),
            ("w", nt),
            ("delta", 1),
            ("f", big_n),
            ("g", big_n),
            ("kappa", big_n),
            ("d", big_n),
            ("r", big_n),
        ]
        if self.p > 0:
            parts.append(("d_lambda", self.ndl))
        return _layout(parts)

    @property
    def np(self) -> int:
        return max(s.stop for s in self.param_slices.values())

    def theta_names(self) -> list[str]:
        """theta's entries in method.md order: -a_{n-1}..-a_0, b_m..b_0, sigma_1..sigma_p."""
        a = [f"-a_{i}" for i in range(self.n - 1, -1, -1)]
        b = [f"b_{j}" for j in range(self.m, -1, -1)]
        s = [f"sigma_{j}" for j in range(1, self.p + 1)]
        return a + b + s

    def as_dict(self) -> dict[str, int]:
        return {"n": self.n, "rho": self.rho, "k": self.k, "p": self.p, "l": self.l}

    @property
    def tag(self) -> str:
        """A short identifier such as ``n4r1k3`` (``n4r1k3p1l0`` with a disturbance model)."""
        base = f"n{self.n}r{self.rho}k{self.k}"
        return base + (f"p{self.p}l{self.l}" if self.p else "")


@dataclass(frozen=True)
class Cost:
    """A generation's predicted law operations, seconds and bytes of C (:meth:`Shape.cost`)."""

    ops: int
    seconds: float
    c_bytes: int


def _layout(parts: list[tuple[str, int]]) -> dict[str, slice]:
    out: dict[str, slice] = {}
    start = 0
    for name, size in parts:
        out[name] = slice(start, start + size)
        start += size
    return out

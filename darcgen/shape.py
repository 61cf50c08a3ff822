"""The shape of a design and the fixed layouts of contract.md (state x, signals, parameters P).

Every array darcgen produces or consumes is laid out here, once, so that the symbolic core, the
emitters, the simulator and the case files cannot disagree about an index.
"""

from __future__ import annotations

from dataclasses import dataclass

from .exceptions import ShapeError

MAX_ORDER = 10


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

    def __post_init__(self) -> None:
        for name in ("n", "rho", "k", "p", "l"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ShapeError(f"{name} must be an integer, got {value!r}")
        n, rho, k, p, l = self.n, self.rho, self.k, self.p, self.l  # noqa: E741
        if not 1 <= n <= MAX_ORDER:
            raise ShapeError(f"order n must be in 1..{MAX_ORDER}, got n = {n}")
        if not 1 <= rho <= n:
            raise ShapeError(f"relative degree rho must be in 1..n = {n}, got rho = {rho}")
        if not 0 <= k <= n - rho:
            raise ShapeError(f"dynamic order k must be in 0..n - rho = {n - rho}, got k = {k}")
        if p < 0:
            raise ShapeError(f"number of disturbance basis functions p must be >= 0, got p = {p}")
        if p > 0 and not 0 <= l <= n - 2:
            raise ShapeError(
                f"disturbance degree l must be in 0..n - 2 = {n - 2} when p > 0, got l = {l}"
                + (" (a disturbance model needs n >= 2)" if n < 2 else "")
            )
        if p == 0 and l != 0:
            raise ShapeError(f"disturbance degree l is only used with p > 0; got l = {l}, p = 0")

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


def _layout(parts: list[tuple[str, int]]) -> dict[str, slice]:
    out: dict[str, slice] = {}
    start = 0
    for name, size in parts:
        out[name] = slice(start, start + size)
        start += size
    return out

"""The D-ARC derivation of method.md §2-§3: K-filters, regressors, N = rho + k backstepping steps,
the u^(k) solve and the projected adaptation, as one single-assignment SymPy program
(:mod:`darcgen.symbolic`).

``derive(shape)`` returns a :class:`Design`: every named quantity of every step (z_i, alpha_i,
D_i, phi_i, c_i, h_i^2, beta_i), tau, the law, and the three functions of contract.md (rhs, law,
init_chain) as SymPy expressions over the program's symbols and the contract's inputs x, y, yr,
q, P.

Nothing is ever expanded: alpha_{i-1} is differentiated by one reverse sweep over the bindings
(chain rule), which yields D_i (the y-partial), the theta_hat gradient for the kappa_i term and
every partial that beta_i contracts with the known time derivatives.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import sympy

from .certificates import check_zero
from .shape import Shape
from .symbolic import Program, StraightLine

#: The contract's functions and their outputs (contract.md), in the order every backend emits.
FUNCTION_OUTPUTS = {"rhs": ("xdot", "u", "z"), "law": ("u_k",), "init_chain": ("x_out",)}


def _dot(a: Sequence[sympy.Expr], b: Sequence[sympy.Expr]) -> sympy.Expr:
    return sympy.Add(*(x * y for x, y in zip(a, b, strict=True)))


def _squared_norm(a: Sequence[sympy.Expr]) -> sympy.Expr:
    return sympy.Add(*(x * x for x in a))


def _factored_norm(prog: Program, a: Sequence[sympy.Symbol]) -> sympy.Expr:
    """||a||^2 with the symbol factor that most entries' definitions share taken out:
    f^2 sum (a_j / f)^2 over those, plus the other entries' squares (exact algebra).

    The kappa_i term's gradient of alpha_1 in theta_hat is omega_j t for every a-entry (t
    from 1 / b_hat_m): written so, the next steps' chain rule differentiates one t^2 and the
    regressor's squares, which sigma_1 already has, instead of seven products; (4,1,3)'s fused
    step takes 204 fewer Cortex-M4F cycles (method.md §3.2.1). Used when at least three entries
    share the factor."""

    def definition(x: sympy.Expr) -> sympy.Expr:
        while isinstance(x, sympy.Symbol) and prog.is_bound(x):
            x = prog.definition(x)
        return x

    defs = [definition(x) for x in a]
    best = Counter(f for d in defs if d.is_Mul for f in dict.fromkeys(d.args)
                   if f.is_Symbol).most_common(1)  # dict: SymPy's order, not a hash
    if not best or best[0][1] < 3:
        return _squared_norm(a)
    f = best[0][0]
    inner = [d / f for d in defs if d.is_Mul and f in d.args]
    rest = [x for x, d in zip(a, defs, strict=True) if not (d.is_Mul and f in d.args)]
    return f * f * _squared_norm(inner) + _squared_norm(rest)


def _weighted_norm(weights: Sequence[sympy.Expr], a: Sequence[sympy.Expr]) -> sympy.Expr:
    return sympy.Add(*(c * x * x for c, x in zip(weights, a, strict=True)))


#: How sigma_i, the damping gain that multiplies z_i in alpha_i, relates to method.md's terms.
_SIGMA = "c_i + d_i D_i^2 + h_i^2 / (4 r_i) (D_1 := 1), collected by phi_ij^2 (varpi_i)"


@dataclass
class Quantity:
    """A named result: one expression per entry (a symbol bound under ``<name>`` or
    ``<name>_<j>``, or an input or number it equals), with how method.md writes it."""

    name: str
    latex: str
    entries: list[sympy.Expr]
    definition: str = ""  # for derived quantities (partials), what they are

    @property
    def is_vector(self) -> bool:
        return len(self.entries) != 1

    def entry_name(self, j: int) -> str:
        """``<name>_<j>`` for entry j of a vector quantity, the name itself for a scalar."""
        return f"{self.name}_{j}" if self.is_vector else self.name


@dataclass
class Step:
    """Everything step i of the backstepping defines (i is 1-based, as in method.md)."""

    i: int
    quantities: dict[str, Quantity] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Quantity:
        return self.quantities[key]


@dataclass
class Inputs:
    """The input symbols, grouped as the contract's arguments (each in contract order)."""

    x: list[sympy.Symbol]
    y: sympy.Symbol
    yr: list[sympy.Symbol]
    q: list[sympy.Symbol]
    P: list[sympy.Symbol]

    def groups(self) -> dict[str, list[sympy.Symbol]]:
        return {"x": self.x, "y": [self.y], "yr": self.yr, "q": self.q, "P": self.P}


@dataclass
class Design:
    """A derived design.

    Attributes
    ----------
    shape : Shape
    program : Program
        Every binding of the derivation, over the input symbols of ``inputs``.
    inputs : Inputs
    steps : list of Step
    named : dict
        Every named quantity by name (z_1, alpha_1, ..., u_k, tau).
    outputs : dict
        Function -> output name -> expressions: rhs: xdot (NX), u (1), z (N); law: u_k (1);
        init_chain: x_out (NX).
    derive_seconds : float
    zero : tuple of str
        The gains fixed at 0 in this law (``derive``'s ``zero``), in ZERO_GAINS order.
    """

    shape: Shape
    program: Program
    inputs: Inputs
    steps: list[Step]
    named: dict[str, Quantity]
    outputs: dict[str, dict[str, list[sympy.Expr]]]
    derive_seconds: float
    zero: tuple[str, ...] = ()
    _lines: dict[str, StraightLine] = field(default_factory=dict, repr=False)

    @property
    def law(self) -> sympy.Expr:
        """u^(k) in terms of the named quantities (``alpha_N - v_{m,N}``)."""
        return self.expression("u_k")

    @property
    def assignments(self) -> list[tuple[sympy.Symbol, sympy.Expr]]:
        """The whole derivation as an ordered single-assignment program."""
        return self.program.assignments

    def expression(self, name: str, j: int = 0) -> sympy.Expr:
        """Entry ``j`` of the named quantity ``name`` in terms of the other named quantities
        and the inputs (its own definition when it is bound under that name; for LaTeX).

        Parameters
        ----------
        name : str
            A key of :attr:`named`, e.g. ``"alpha_2"`` or ``"phi_1"``.
        j : int
            The entry of a vector quantity.
        """
        q = self.named[name]
        entry = q.entries[j]
        if self.program.is_bound(entry) and entry.name == q.entry_name(j):
            return self.program.inline(entry, keep=[entry])
        return self.program.inline(entry)

    def straight_line(self, function: str) -> StraightLine:
        """One contract function as a pruned program after ``sympy.cse`` (computed once)."""
        if function not in self._lines:
            flat = [e for group in self.outputs[function].values() for e in group]
            self._lines[function] = self.program.straight_line(flat)
        return self._lines[function]

    def op_count(self, function: str) -> int:
        """Operations of one contract function as emitted (after pruning and CSE)."""
        return self.straight_line(function).op_count

    def lambdify(self, groups: dict[str, list[sympy.Expr]]
                 ) -> Callable[..., dict[str, list[Any]]]:
        """A NumPy callable ``f(x, y, yr, q, P) -> {group: values}`` of any expressions of the
        program (e.g. a step's phi_i), by ``sympy.lambdify``: independent of darcgen's emitters.

        Parameters
        ----------
        groups : dict
            Name -> expressions over the program's symbols and inputs.
        """
        keys = list(groups)
        flat = [e for key in keys for e in groups[key]]
        line = self.program.straight_line(flat)
        args = [self.inputs.x, self.inputs.y, self.inputs.yr, self.inputs.q, self.inputs.P]
        f = sympy.lambdify(args, line.outputs, modules="numpy",
                           cse=lambda _: (line.assignments, line.outputs))  # fmt: skip

        def call(x, y, yr, q, P) -> dict[str, list[Any]]:
            values, out, start = f(x, y, yr, q, P), {}, 0
            for key in keys:
                out[key] = list(values[start:start + len(groups[key])])
                start += len(groups[key])
            return out

        return call


# ---------------------------------------------------------------------------------------------
def derive(shape: Shape, progress: Callable[[int, int], None] | None = None, *,
           zero: Iterable[str] = ()) -> Design:
    """Derive the D-ARC controller of ``shape`` (method.md §3).

    Parameters
    ----------
    shape : Shape
        (n, rho, k, p, l); invalid shapes are rejected when the Shape is built.
    progress : callable, optional
        Called as ``progress(step, N)`` after each backstepping step (for progress bars).
    zero : iterable of str
        Gains of :data:`~darcgen.certificates.ZERO_GAINS` fixed at 0 in the law (method.md
        §3.6): their terms are left out of the derivation, so the program is shorter; P keeps
        its layout, and a P with such an entry nonzero is refused (``check_params``,
        ``certificates.validate``).

    Returns
    -------
    Design

    Raises
    ------
    ParameterError
        A name in ``zero`` is not one of :data:`~darcgen.certificates.ZERO_GAINS`.
    """
    fixed = check_zero(zero)
    start = time.perf_counter()
    builder = _Builder(shape, fixed)
    builder.build(progress)
    return Design(
        shape=shape,
        zero=fixed,
        program=builder.prog,
        inputs=builder.inputs,
        steps=builder.steps,
        named=builder.named,
        outputs=builder.outputs,
        derive_seconds=time.perf_counter() - start,
    )


class _Builder:
    """Holds the intermediate vectors of one derivation; each method is one part of method.md."""

    def __init__(self, shape: Shape, zero: tuple[str, ...] = ()) -> None:
        self.shape = shape
        self.prog = Program()
        self.steps: list[Step] = []
        self.named: dict[str, Quantity] = {}
        self.outputs: dict[str, dict[str, list[sympy.Expr]]] = {}
        self._declare_inputs()
        for name in zero:  # after the inputs: P keeps its leaves, the law reads 0 instead
            self.params[name] = [sympy.Integer(0)] * len(self.params[name])

    # -- leaves ----------------------------------------------------------------------------------
    def _declare_inputs(self) -> None:
        s, leaf = self.shape, self.prog.leaf
        n, nt = s.n, s.ntheta
        self.eta = [leaf(f"eta_{i}") for i in range(1, n + 1)]
        self.lam = [leaf(f"lambda_{i}") for i in range(1, n + 1)]
        self.psi = [[leaf(f"psi_{j}_{i}") for i in range(1, n + 1)] for j in range(1, s.p + 1)]
        self.theta_hat = [leaf(f"theta_hat_{j}") for j in range(nt)]
        self.chain = [leaf(f"u_{j}") for j in range(s.k)]
        x = self.eta + self.lam + [v for psi_j in self.psi for v in psi_j] + self.theta_hat
        x += self.chain
        self.y = leaf("y")
        self.yr = [leaf(f"yr_{j}") for j in range(s.nyr)]
        self.q = [leaf(f"q_{j}") for j in range(1, s.p + 1)]
        params: dict[str, list[sympy.Symbol]] = {}
        for name, sl in s.param_slices.items():
            size = sl.stop - sl.start
            if name == "delta":
                params[name] = [leaf("delta")]
            elif name == "d_lambda":  # d_l .. d_0, named by power of s
                params[name] = [leaf(f"d_lambda_{s.l - j}") for j in range(size)]
            else:
                base = 0 if name in ("theta_min", "theta_max", "gamma", "w") else 1
                params[name] = [leaf(f"{name}_{j + base}") for j in range(size)]
        self.params = params
        P = [v for name in s.param_slices for v in params[name]]
        self.inputs = Inputs(x=x, y=self.y, yr=self.yr, q=self.q, P=P)
        # u^(j) placeholder for the one derivative that must never reach a formula (checked)
        self._u_unknown = leaf("u_unknown")

    # -- helpers ---------------------------------------------------------------------------------
    def _a0(self, w: list[sympy.Expr]) -> list[sympy.Expr]:
        """A0 w: (A0 w)_i = -k_i w_1 + w_{i+1}, w_{n+1} := 0."""
        k = self.params["k_obs"]
        n = self.shape.n
        return [-k[i] * w[0] + (w[i + 1] if i + 1 < n else 0) for i in range(n)]

    def _name(self, step: Step | None, key: str, name: str, latex: str,
              exprs: list[sympy.Expr], definition: str = "") -> list[sympy.Expr]:
        """Bind every entry under its method.md name and record the quantity."""
        q = Quantity(name=name, latex=latex, entries=[], definition=definition)
        q.entries = [self.prog.bind(e, q.entry_name(j) if len(exprs) != 1 else name)
                     for j, e in enumerate(exprs)]  # fmt: skip
        self.named[name] = q
        if step is not None:
            step.quantities[key] = q
        return q.entries

    # -- method.md §2 ----------------------------------------------------------------------------
    def _filters(self) -> None:
        s = self.shape
        n, m, p = s.n, s.m, s.p
        eta_pow: list[list[sympy.Expr]] = [list(self.eta)]
        for _ in range(n):
            eta_pow.append(self._a0(eta_pow[-1]))
        self.xi = [-v for v in eta_pow[n]]
        # Xi_col(i) = A0^{n-i} eta, i = 1..n; Xi[row][col]
        self.Xi_col = [eta_pow[n - i] for i in range(1, n + 1)]
        v: list[list[sympy.Expr]] = [list(self.lam)]
        for _ in range(m):
            v.append(self._a0(v[-1]))
        self.v_m = v[m] + [sympy.Integer(0)]  # v_{m,n+1} := 0 (index n)
        zero = sympy.Integer(0)
        d_lambda = self.params.get("d_lambda", [])
        # F = [0 .. 0, d_l .. d_0]: d_l in row n - l (1-based)
        self.F = [zero] * (n - s.l - 1) + d_lambda if p > 0 else []

        def second(vec: list[sympy.Expr]) -> sympy.Expr:  # row 2 of a filter vector (0 if n = 1)
            return vec[1] if n > 1 else zero

        # regressor omega without its b_m entry (omega_bar) and the entry itself
        a_part = [second(self.Xi_col[0]) + self.y] + [second(self.Xi_col[i]) for i in range(1, n)]
        b_part = [second(v[j]) for j in range(m, -1, -1)]
        s_part = [second(psi_j) for psi_j in self.psi]
        ib = s.ib
        u_now = self.chain[0] if s.k >= 1 else self._u_unknown
        omega = a_part + [b_part[0] + (u_now if s.rho == 1 else 0)] + b_part[1:] + s_part
        (self.xi_2,) = self._name(None, "xi_2", "xi_2", r"\xi_2", [second(self.xi)])
        self.omega = self._name(None, "omega", "omega", r"\omega", omega)
        self.omega_bar = list(self.omega)
        self.omega_bar[ib] = zero
        self.u_now = u_now
        # nu_i = v_{m,i+1} + [i >= rho] u^{(i-rho)}, i = 1..N-1 (1-based list index)
        self.nu = {
            i: self.v_m[i] + (self.chain[i - s.rho] if i >= s.rho else 0)
            for i in range(1, s.nsteps)
        }

    def _time_derivative(self) -> dict[sympy.Symbol, sympy.Expr]:
        """Known time derivative of every input alpha may depend on (beta_i contracts with it).

        theta_hat and q get none: theta_hat' is dominated through kappa_i (method.md §3) and the
        basis signals' derivatives are not inputs of the contract.
        """
        s = self.shape
        n = s.n
        e_n = [0] * (n - 1) + [1]
        rate: dict[sympy.Symbol, sympy.Expr] = {}
        rate[self.y] = self.prog.bind(self.xi_2 + _dot(self.omega, self.theta_hat))
        for leaf, d in zip(self.eta, [a + b * self.y for a, b in zip(self._a0(self.eta), e_n)]):
            rate[leaf] = d
        for leaf, d in zip(self.lam, [a + b * self.u_now for a, b in zip(self._a0(self.lam), e_n)]):
            rate[leaf] = d
        for j, psi_j in enumerate(self.psi):
            for leaf, a, f in zip(psi_j, self._a0(psi_j), self.F):
                rate[leaf] = a + f * self.q[j]
        for j, leaf in enumerate(self.chain):
            rate[leaf] = self.chain[j + 1] if j + 1 < s.k else self._u_unknown
        for j, leaf in enumerate(self.yr[:-1]):
            rate[leaf] = self.yr[j + 1]
        return rate

    # -- method.md §3 ----------------------------------------------------------------------------
    def build(self, progress: Callable[[int, int], None] | None) -> None:
        s = self.shape
        self._filters()
        rate = self._time_derivative()
        leaves = list(self.prog.sort(rate))
        P = self.params
        big_n, ib = s.nsteps, s.ib
        gamma, w, delta = P["gamma"], P["w"], P["delta"][0]
        b_hat = self.theta_hat[ib]
        lo, hi = P["theta_min"][ib], P["theta_max"][ib]
        (b_low,) = self._name(None, "b_low", "b_low", r"b_{\mathrm{low}}",
                              [sympy.Piecewise((lo, lo > 0), (hi, True))])  # fmt: skip

        z: dict[int, sympy.Expr] = {}
        alpha: dict[int, sympy.Expr] = {}
        phi: dict[int, list[sympy.Expr]] = {}
        dy: dict[int, sympy.Expr] = {}  # D_i (i >= 2)
        for i in range(1, big_n + 1):
            step = Step(i)
            self.steps.append(step)
            f_i, g_i, kappa_i = P["f"][i - 1], P["g"][i - 1], P["kappa"][i - 1]
            d_i, r_i = P["d"][i - 1], P["r"][i - 1]
            if i == 1:
                (z[1],) = self._name(step, "z", "z_1", "z_{1}", [self.y - self.yr[0]])
                (mu_1,) = self._name(step, "mu", "mu_1", r"\mu_1", [
                    self.xi_2 + _dot(self.omega_bar, self.theta_hat) - self.yr[1]])
                phi_i = list(self.omega_bar)
                phi_i[ib] = -(mu_1 / b_hat)
                phi_i = self._name(step, "phi", "phi_1", r"\phi_{1}", phi_i)
                self._name(step, "c", "c_1", "c_{1}", [
                    f_i + g_i * _squared_norm([gm * ph for gm, ph in zip(gamma, phi_i)])])
                self._name(step, "h2", "h2_1", "h_{1}^2", [
                    2 * (_squared_norm([wj * ph for wj, ph in zip(w, phi_i)]) + delta * delta)])
                varpi = self._weights(step, i)
                (sigma_i,) = self._name(step, "sigma", "sigma_1", r"\sigma_{1}", [
                    f_i + d_i + delta * delta / (2 * r_i) + _weighted_norm(varpi, phi_i)],
                    definition=_SIGMA)
                alpha_i = -(mu_1 / b_hat) - sigma_i * z[1] / b_low
            else:
                (z[i],) = self._name(step, "z", f"z_{i}", f"z_{{{i}}}",
                                     [self.nu[i - 1] - alpha[i - 1]])  # fmt: skip
                grad = self.prog.gradient(alpha[i - 1], leaves + self.theta_hat)
                partial = dict(zip(leaves, grad[: len(leaves)], strict=True))
                (D_i,) = self._name(step, "D", f"D_{i}", f"D_{{{i}}}", [partial[self.y]],
                                    definition=rf"\partial \alpha_{{{i - 1}}} / \partial y")
                grad_theta = self._name(
                    step, "dalpha_dtheta", f"dalpha_{i - 1}_dtheta",
                    rf"\partial \alpha_{{{i - 1}}} / \partial \hat\theta", grad[len(leaves):],
                    definition=f"gradient of alpha_{i - 1} in theta_hat")
                (beta_i,) = self._name(
                    step, "beta", f"beta_{i}", rf"\beta_{{{i}}}",
                    [sympy.Add(*(partial[leaf] * rate[leaf] for leaf in leaves))],
                    definition=f"known part of d alpha_{i - 1}/dt (method.md §3)")
                phi_i = [-D_i * om for om in self.omega]
                if i == 2:
                    phi_i[ib] = phi_i[ib] + z[1]
                phi_i = self._name(step, "phi", f"phi_{i}", rf"\phi_{{{i}}}", phi_i)
                self._name(step, "c", f"c_{i}", f"c_{{{i}}}", [
                    f_i + g_i * _squared_norm([gm * ph for gm, ph in zip(gamma, phi_i)])
                    + kappa_i * _squared_norm(grad_theta)])
                self._name(step, "h2", f"h2_{i}", f"h_{{{i}}}^2", [
                    2 * (_squared_norm([wj * ph for wj, ph in zip(w, phi_i)])
                         + D_i * D_i * (delta * delta))])
                varpi = self._weights(step, i)
                # phi_ij = -D_i omega_j but for phi_2's b_m entry, so D_i^2 factors out of the rest
                own = [j for j in range(s.ntheta) if not (i == 2 and j == ib)]
                (sigma_i,) = self._name(step, "sigma", f"sigma_{i}", rf"\sigma_{{{i}}}", [
                    f_i + kappa_i * _factored_norm(self.prog, grad_theta)
                    + (d_i + delta * delta / (2 * r_i)
                       + _weighted_norm([varpi[j] for j in own], [self.omega[j] for j in own]))
                    * D_i * D_i
                    + _weighted_norm([varpi[j] for j in range(s.ntheta) if j not in own],
                                     [phi_i[j] for j in range(s.ntheta) if j not in own])],
                    definition=_SIGMA)
                back = -(b_hat * z[1]) if i == 2 else -z[i - 1]
                alpha_i = (back + P["k_obs"][i - 1] * self.v_m[0] + beta_i - sigma_i * z[i])
            phi[i] = phi_i
            dy[i] = D_i if i >= 2 else sympy.Integer(1)
            (alpha[i],) = self._name(step, "alpha", f"alpha_{i}", rf"\alpha_{{{i}}}", [alpha_i])
            if progress is not None:
                progress(i, big_n)

        (u_k,) = self._name(None, "u_k", "u_k", f"u^{{({s.k})}}", [alpha[big_n] - self.v_m[big_n]])
        # phi_ij = -D_i omega_j for i >= 2 (but phi_2's b_m entry, which adds z_1): so
        # tau_j = phi_1j z_1 - omega_j sum_{i >= 2} D_i z_i, the sum formed once
        lumped = self.prog.bind(-sympy.Add(*(dy[i] * z[i] for i in range(2, big_n + 1))))
        tau = [phi[1][j] * z[1] + self.omega[j] * lumped
               + (z[1] * z[2] if j == ib and big_n >= 2 else 0) for j in range(s.ntheta)]
        tau = self._name(None, "tau", "tau", r"\tau", tau)
        self._outputs(u_k, tau, z, alpha)

    def _weights(self, step: Step, i: int) -> list[sympy.Expr]:
        """varpi_ij = g_i gamma_j^2 + w_j^2 / (2 r_i): c_i's and h_i^2's weights of phi_ij^2 in
        sigma_i, one parameter-only number per entry (so phi_ij^2 is weighted once, and its
        partials carry one factor instead of two)."""
        P = self.params
        g_i, r_i = P["g"][i - 1], P["r"][i - 1]
        return self._name(step, "varpi", f"varpi_{i}", rf"\varpi_{{{i}}}", [
            g_i * gm * gm + wj * wj / (2 * r_i) for gm, wj in zip(P["gamma"], P["w"])],
            definition="weights of phi_i^2 in sigma_i: g_i gamma_j^2 + w_j^2 / (2 r_i)")

    def _outputs(self, u_k: sympy.Expr, tau: list[sympy.Expr], z: dict[int, sympy.Expr],
                 alpha: dict[int, sympy.Expr]) -> None:
        s, prog, P = self.shape, self.prog, self.params
        forbidden = [self._u_unknown]
        if prog.depends_on(u_k, forbidden):
            raise AssertionError("the law depends on an input derivative it cannot know")
        u = self.chain[0] if s.k >= 1 else u_k
        n = s.n
        e_n = [0] * (n - 1) + [1]
        eta_dot = [a + b * self.y for a, b in zip(self._a0(self.eta), e_n)]
        lam_dot = [a + b * u for a, b in zip(self._a0(self.lam), e_n)]
        psi_dot = [a + f * self.q[j] for j, psi_j in enumerate(self.psi)
                   for a, f in zip(self._a0(psi_j), self.F)]
        theta_dot = [
            _project(th, lo, hi, prog.bind(gm * t))
            for th, lo, hi, gm, t in zip(self.theta_hat, P["theta_min"], P["theta_max"],
                                         P["gamma"], tau)
        ]
        chain_dot = self.chain[1:] + [u_k] if s.k >= 1 else []
        xdot = [sympy.sympify(e) for e in eta_dot + lam_dot + psi_dot + theta_dot + chain_dot]
        zs = [z[i] for i in range(1, s.nsteps + 1)]
        for expr in xdot + zs:
            if prog.depends_on(expr, forbidden):
                raise AssertionError("the state derivative depends on an unknown input derivative")
        # init_chain: u^(j) so that z_{rho+j+1} = 0, solved in order (each linear in the newest)
        solved: dict[sympy.Symbol, sympy.Expr] = {}
        for j in range(s.k):
            value = alpha[s.rho + j] - self.v_m[s.rho + j]
            (solved[self.chain[j]],) = prog.substitute([value], solved)
        x_out = [solved.get(leaf, leaf) for leaf in self.inputs.x]
        self.outputs = {
            "rhs": {"xdot": xdot, "u": [sympy.sympify(u)], "z": zs},
            "law": {"u_k": [u_k]},
            "init_chain": {"x_out": x_out},
        }


def _project(theta: sympy.Expr, lo: sympy.Expr, hi: sympy.Expr, rate: sympy.Expr) -> sympy.Expr:
    """Discontinuous projection of one rate (method.md §3): 0 when pushing out of the box."""
    if rate == 0:
        return rate
    pushing_out = sympy.Or(sympy.And(theta >= hi, rate > 0), sympy.And(theta <= lo, rate < 0))
    return sympy.Piecewise((sympy.Integer(0), pushing_out), (rate, True))

"""The D-ARC derivation of method.md §2-§3: K-filters, regressors, N = rho + k backstepping steps,
the u^(k) solve and the projected adaptation, built on the shared graph of :mod:`darcgen.graph`.

``derive(shape)`` returns a :class:`Design`: every named quantity of every step (z_i, alpha_i,
D_i, phi_i, c_i, h_i^2, beta_i), tau, the law, and the three functions of contract.md (rhs, law,
init_chain) as outputs of one graph over the contract's inputs x, y, yr, q, P.

Nothing is ever expanded: alpha_{i-1} is differentiated by one reverse sweep through the graph
(chain rule), which yields D_i (the y-partial), the theta_hat gradient for the kappa_i term and
every partial that beta_i contracts with the known time derivatives.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .graph import Graph, Node, dot, squared_norm
from .shape import Shape


@dataclass
class Quantity:
    """A named result: a scalar or a vector of graph nodes, with how method.md writes it."""

    name: str
    latex: str
    nodes: list[Node]
    definition: str = ""  # for derived quantities (partials), what they are

    @property
    def is_vector(self) -> bool:
        return len(self.nodes) != 1


@dataclass
class Step:
    """Everything step i of the backstepping defines (i is 1-based, as in method.md)."""

    i: int
    quantities: dict[str, Quantity] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Quantity:
        return self.quantities[key]


@dataclass
class Inputs:
    """The leaves of the graph, grouped as the contract's arguments (each in contract order)."""

    x: list[Node]
    y: Node
    yr: list[Node]
    q: list[Node]
    P: list[Node]

    def groups(self) -> dict[str, list[Node]]:
        return {"x": self.x, "y": [self.y], "yr": self.yr, "q": self.q, "P": self.P}


@dataclass
class Design:
    """A derived design. ``outputs`` holds the contract's functions as lists of graph nodes:

    rhs: xdot (NX), u (1), z (N); law: u_k (1); init_chain: x_out (NX).
    """

    shape: Shape
    graph: Graph
    inputs: Inputs
    steps: list[Step]
    named: dict[str, Quantity]
    outputs: dict[str, dict[str, list[Node]]]
    derive_seconds: float

    def op_count(self, function: str) -> int:
        """Operations of one contract function after sharing (hash-consing is CSE)."""
        nodes = [n.i for group in self.outputs[function].values() for n in group]
        return self.graph.count_ops(nodes)


# ---------------------------------------------------------------------------------------------
def derive(shape: Shape, progress: Callable[[int, int], None] | None = None) -> Design:
    """Derive the D-ARC controller of ``shape`` (method.md §3).

    Parameters
    ----------
    shape : Shape
        (n, rho, k, p, l); invalid shapes are rejected when the Shape is built.
    progress : callable, optional
        Called as ``progress(step, N)`` after each backstepping step (for progress bars).

    Returns
    -------
    Design
    """
    start = time.perf_counter()
    builder = _Builder(shape)
    builder.build(progress)
    return Design(
        shape=shape,
        graph=builder.g,
        inputs=builder.inputs,
        steps=builder.steps,
        named=builder.named,
        outputs=builder.outputs,
        derive_seconds=time.perf_counter() - start,
    )


class _Builder:
    """Holds the intermediate vectors of one derivation; each method is one part of method.md."""

    def __init__(self, shape: Shape) -> None:
        self.shape = shape
        self.g = Graph()
        self.steps: list[Step] = []
        self.named: dict[str, Quantity] = {}
        self.outputs: dict[str, dict[str, list[Node]]] = {}
        self._declare_inputs()

    # -- leaves ----------------------------------------------------------------------------------
    def _sym(self, name: str) -> Node:
        return Node(self.g, self.g.symbol(name))

    def _declare_inputs(self) -> None:
        s = self.shape
        n, nt = s.n, s.ntheta
        self.eta = [self._sym(f"eta_{i}") for i in range(1, n + 1)]
        self.lam = [self._sym(f"lambda_{i}") for i in range(1, n + 1)]
        self.psi = [[self._sym(f"psi_{j}_{i}") for i in range(1, n + 1)] for j in range(1, s.p + 1)]
        self.theta_hat = [self._sym(f"theta_hat_{j}") for j in range(nt)]
        self.chain = [self._sym(f"u_{j}") for j in range(s.k)]
        x = self.eta + self.lam + [v for psi_j in self.psi for v in psi_j] + self.theta_hat
        x += self.chain
        self.y = self._sym("y")
        self.yr = [self._sym(f"yr_{j}") for j in range(s.nyr)]
        self.q = [self._sym(f"q_{j}") for j in range(1, s.p + 1)]
        params: dict[str, list[Node]] = {}
        for name, sl in s.param_slices.items():
            size = sl.stop - sl.start
            if name == "delta":
                params[name] = [self._sym("delta")]
            elif name == "d_lambda":  # d_l .. d_0, named by power of s
                params[name] = [self._sym(f"d_lambda_{s.l - j}") for j in range(size)]
            else:
                base = 0 if name in ("theta_min", "theta_max", "gamma", "w") else 1
                params[name] = [self._sym(f"{name}_{j + base}") for j in range(size)]
        self.params = params
        P = [v for name in s.param_slices for v in params[name]]
        self.inputs = Inputs(x=x, y=self.y, yr=self.yr, q=self.q, P=P)
        # u^(j) placeholders for quantities that must never reach a formula (checked at the end)
        self._u_unknown = self._sym("u_unknown")

    # -- helpers ---------------------------------------------------------------------------------
    def _a0(self, w: list[Node]) -> list[Node]:
        """A0 w: (A0 w)_i = -k_i w_1 + w_{i+1}, w_{n+1} := 0."""
        k = self.params["k_obs"]
        n = self.shape.n
        return [-k[i] * w[0] + (w[i + 1] if i + 1 < n else 0) for i in range(n)]

    def _name(self, step: Step | None, key: str, name: str, latex: str, nodes: list[Node],
              definition: str = "") -> list[Node]:
        q = Quantity(name=name, latex=latex, nodes=nodes, definition=definition)
        self.named[name] = q
        if step is not None:
            step.quantities[key] = q
        return nodes

    # -- method.md §2 ----------------------------------------------------------------------------
    def _filters(self) -> None:
        s = self.shape
        n, m, p = s.n, s.m, s.p
        eta_pow = [self.eta]
        for _ in range(n):
            eta_pow.append(self._a0(eta_pow[-1]))
        self.xi = [-v for v in eta_pow[n]]
        # Xi_col(i) = A0^{n-i} eta, i = 1..n; Xi[row][col]
        self.Xi_col = [eta_pow[n - i] for i in range(1, n + 1)]
        v = [self.lam]
        for _ in range(m):
            v.append(self._a0(v[-1]))
        self.v = v  # v[j] = A0^j lambda
        self.v_m = v[m] + [Node(self.g, self.g.zero)]  # v_{m,n+1} := 0 (index n)
        zero = Node(self.g, self.g.zero)
        d_lambda = self.params.get("d_lambda", [])
        # F = [0 .. 0, d_l .. d_0]: d_l in row n - l (1-based)
        self.F = [zero] * (n - s.l - 1) + d_lambda if p > 0 else []
        def second(vec: list[Node]) -> Node:  # row 2 of a filter vector (0 when n = 1)
            return vec[1] if n > 1 else zero

        # regressor omega without its b_m entry (omega_bar) and the entry itself
        a_part = [second(self.Xi_col[0]) + self.y] + [second(self.Xi_col[i]) for i in range(1, n)]
        b_part = [second(v[j]) for j in range(m, -1, -1)]
        s_part = [second(psi_j) for psi_j in self.psi]
        self.omega_bar = a_part + [zero] + b_part[1:] + s_part
        ib = s.ib
        u_now = self.chain[0] if s.k >= 1 else self._u_unknown
        self.omega = list(self.omega_bar)
        self.omega[ib] = b_part[0] + (u_now if s.rho == 1 else 0)
        self.u_now = u_now
        # nu_i = v_{m,i+1} + [i >= rho] u^{(i-rho)}, i = 1..N-1 (1-based list index)
        self.nu = {
            i: self.v_m[i] + (self.chain[i - s.rho] if i >= s.rho else 0)
            for i in range(1, s.nsteps)
        }
        self.xi_2 = second(self.xi)
        self._name(None, "xi_2", "xi_2", r"\xi_2", [self.xi_2])
        self._name(None, "omega", "omega", r"\omega", self.omega)

    def _time_derivative(self) -> dict[int, Node]:
        """Known time derivative of every leaf alpha may depend on (beta_i contracts with it).

        theta_hat and q get none: theta_hat' is dominated through kappa_i (method.md §3) and the
        basis signals' derivatives are not inputs of the contract.
        """
        s = self.shape
        n = s.n
        e_n = [0] * (n - 1) + [1]
        rate: dict[int, Node] = {}
        y_hat_dot = self.xi_2 + dot(self.omega, self.theta_hat)
        rate[self.y.i] = y_hat_dot
        for leaf, d in zip(self.eta, [a + b * self.y for a, b in zip(self._a0(self.eta), e_n)]):
            rate[leaf.i] = d
        for leaf, d in zip(self.lam, [a + b * self.u_now for a, b in zip(self._a0(self.lam), e_n)]):
            rate[leaf.i] = d
        for j, psi_j in enumerate(self.psi):
            for leaf, a, f in zip(psi_j, self._a0(psi_j), self.F):
                rate[leaf.i] = a + f * self.q[j]
        for j, leaf in enumerate(self.chain):
            rate[leaf.i] = self.chain[j + 1] if j + 1 < s.k else self._u_unknown
        for j, leaf in enumerate(self.yr[:-1]):
            rate[leaf.i] = self.yr[j + 1]
        self.y_hat_dot = y_hat_dot
        return rate

    # -- method.md §3 ----------------------------------------------------------------------------
    def build(self, progress: Callable[[int, int], None] | None) -> None:
        s = self.shape
        self._filters()
        rate = self._time_derivative()
        P = self.params
        big_n, ib = s.nsteps, s.ib
        gamma, w, delta = P["gamma"], P["w"], P["delta"][0]
        b_hat = self.theta_hat[ib]
        b_low = Node(self.g, self.g.select_nearest_zero(P["theta_min"][ib].i, P["theta_max"][ib].i))
        self._name(None, "b_low", "b_low", r"b_{\mathrm{low}}", [b_low])
        theta_leaves = [t.i for t in self.theta_hat]
        zero = Node(self.g, self.g.zero)

        z: dict[int, Node] = {1: self.y - self.yr[0]}
        alpha: dict[int, Node] = {}
        phi: dict[int, list[Node]] = {}
        for i in range(1, big_n + 1):
            step = Step(i)
            self.steps.append(step)
            f_i, g_i, kappa_i = P["f"][i - 1], P["g"][i - 1], P["kappa"][i - 1]
            d_i, r_i = P["d"][i - 1], P["r"][i - 1]
            if i == 1:
                mu_1 = self.xi_2 + dot(self.omega_bar, self.theta_hat) - self.yr[1]
                self._name(step, "mu", "mu_1", r"\mu_1", [mu_1])
                phi_i = list(self.omega_bar)
                phi_i[ib] = -(mu_1 / b_hat)
                c_i = f_i + g_i * squared_norm([gm * ph for gm, ph in zip(gamma, phi_i)])
                h2_i = 2 * (squared_norm([wj * ph for wj, ph in zip(w, phi_i)]) + delta * delta)
                alpha_i = -(mu_1 / b_hat) - (c_i + d_i + h2_i / (4 * r_i)) * z[1] / b_low
            else:
                z[i] = self.nu[i - 1] - alpha[i - 1]
                leaves = sorted(rate)
                grad = self.g.gradient(alpha[i - 1].i, leaves + theta_leaves)
                partial = dict(zip(leaves, grad[: len(leaves)]))
                grad_theta = [Node(self.g, a) for a in grad[len(leaves):]]
                D_i = Node(self.g, partial[self.y.i])
                beta_i = Node(self.g, self.g.total(
                    self.g.mul(partial[leaf], rate[leaf].i) for leaf in leaves
                ))
                self._name(step, "D", f"D_{i}", f"D_{{{i}}}", [D_i],
                           definition=rf"\partial \alpha_{{{i - 1}}} / \partial y")
                self._name(step, "dalpha_dtheta", f"dalpha_{i - 1}_dtheta",
                           rf"\partial \alpha_{{{i - 1}}} / \partial \hat\theta", grad_theta,
                           definition=f"gradient of alpha_{i - 1} in theta_hat")
                self._name(step, "beta", f"beta_{i}", rf"\beta_{{{i}}}", [beta_i],
                           definition=f"known part of d alpha_{i - 1}/dt (method.md §3)")
                phi_i = [-D_i * om for om in self.omega]
                if i == 2:
                    phi_i[ib] = phi_i[ib] + z[1]
                c_i = (f_i + g_i * squared_norm([gm * ph for gm, ph in zip(gamma, phi_i)])
                       + kappa_i * squared_norm(grad_theta))
                h2_i = 2 * (squared_norm([wj * ph for wj, ph in zip(w, phi_i)])
                            + D_i * D_i * (delta * delta))
                back = -(b_hat * z[1]) if i == 2 else -z[i - 1]
                alpha_i = (back + P["k_obs"][i - 1] * self.v_m[0] + beta_i
                           - (c_i + d_i * D_i * D_i + h2_i / (4 * r_i)) * z[i])
            phi[i], alpha[i] = phi_i, alpha_i
            self._name(step, "z", f"z_{i}", f"z_{{{i}}}", [z[i]])
            self._name(step, "phi", f"phi_{i}", rf"\phi_{{{i}}}", phi_i)
            self._name(step, "c", f"c_{i}", f"c_{{{i}}}", [c_i])
            self._name(step, "h2", f"h2_{i}", f"h_{{{i}}}^2", [h2_i])
            self._name(step, "alpha", f"alpha_{i}", rf"\alpha_{{{i}}}", [alpha_i])
            if progress is not None:
                progress(i, big_n)

        u_k = alpha[big_n] - self.v_m[big_n]
        self._name(None, "u_k", "u_k", f"u^{{({s.k})}}", [u_k])
        tau = [sum((phi[i][j] * z[i] for i in range(1, big_n + 1)), zero)
               for j in range(s.ntheta)]
        self._name(None, "tau", "tau", r"\tau", tau)
        self._outputs(u_k, tau, z, alpha)

    def _outputs(self, u_k: Node, tau: list[Node], z: dict[int, Node],
                 alpha: dict[int, Node]) -> None:
        s, g, P = self.shape, self.g, self.params
        forbidden = [self._u_unknown.i]
        if g.depends_on(u_k.i, forbidden):
            raise AssertionError("the law depends on an input derivative it cannot know")
        u = self.chain[0] if s.k >= 1 else u_k
        n = s.n
        e_n = [0] * (n - 1) + [1]
        eta_dot = [a + b * self.y for a, b in zip(self._a0(self.eta), e_n)]
        lam_dot = [a + b * u for a, b in zip(self._a0(self.lam), e_n)]
        psi_dot = [a + f * self.q[j] for j, psi_j in enumerate(self.psi)
                   for a, f in zip(self._a0(psi_j), self.F)]
        theta_dot = [
            Node(g, g.project(th.i, lo.i, hi.i, (gm * t).i))
            for th, lo, hi, gm, t in zip(self.theta_hat, P["theta_min"], P["theta_max"],
                                         P["gamma"], tau)
        ]
        chain_dot = self.chain[1:] + [u_k] if s.k >= 1 else []
        xdot = eta_dot + lam_dot + psi_dot + theta_dot + chain_dot
        zs = [z[i] for i in range(1, s.nsteps + 1)]
        for node in xdot + zs:
            if g.depends_on(node.i, forbidden):
                raise AssertionError("the state derivative depends on an unknown input derivative")
        # init_chain: u^(j) so that z_{rho+j+1} = 0, solved in order (each linear in the newest)
        solved: dict[int, int] = {}
        for j in range(s.k):
            value = alpha[s.rho + j] - self.v_m[s.rho + j]
            (solved[self.chain[j].i],) = g.substitute([value.i], solved)
        x_out = [Node(g, solved.get(leaf.i, leaf.i)) for leaf in self.inputs.x]
        self.outputs = {
            "rhs": {"xdot": xdot, "u": [u], "z": zs},
            "law": {"u_k": [u_k]},
            "init_chain": {"x_out": x_out},
        }

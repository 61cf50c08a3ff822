"""The equations of a design for a reader: every named quantity in terms of earlier ones.

Each formula is :meth:`Design.expression` of a quantity: its binding with only the unnamed
intermediates opened, so alpha_2 reads as an expression in z_2, beta_2, c_2, ... rather than
thousands of expanded terms. D_i, the theta_hat gradient and beta_i are derivatives that the
derivation builds by the chain rule; their expressions are the large part of the program, so
they are shown by their definitions (method.md §3). Used by the markdown backend and by
``darcgen show``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import sympy

from ..design import Design, Quantity

#: Keys of a step's quantities in the order a step is read. The theta_hat gradient of
#: alpha_{i-1} (dalpha_dtheta) is not listed: its entries appear in c_i and sigma_i as the
#: partials they are.
STEP_ORDER = ("z", "mu", "D", "beta", "phi", "c", "h2", "varpi", "sigma", "alpha")

#: LaTeX of the contract's input names (first full match wins).
_INPUT_LATEX = [
    (r"eta_(\d+)", r"\\eta_{\1}"),
    (r"lambda_(\d+)", r"\\lambda_{\1}"),
    (r"psi_(\d+)_(\d+)", r"\\Psi_{\1,\2}"),
    (r"theta_hat_(\d+)", r"\\hat\\theta_{\1}"),
    (r"u_0", "u"),
    (r"u_(\d+)", r"u^{(\1)}"),
    (r"yr_0", "y_r"),
    (r"yr_(\d+)", r"y_r^{(\1)}"),
    (r"q_(\d+)", r"q_{\1}"),
    (r"k_obs_(\d+)", r"k_{\1}"),
    (r"theta_(min|max)_(\d+)", r"\\theta_{\\\1,\2}"),
    (r"gamma_(\d+)", r"\\Gamma_{\1}"),
    (r"w_(\d+)", r"W_{\1}"),
    (r"kappa_(\d+)", r"\\kappa_{\1}"),
    (r"d_lambda_(\d+)", r"d^{\\Lambda}_{\1}"),
    (r"(f|g|d|r)_(\d+)", r"\1_{\2}"),
    (r"delta", r"\\delta"),
    (r"y", "y"),
]


@dataclass(frozen=True)
class Entry:
    """One line of an equation: ``name`` (contract name), its right-hand side in LaTeX and text."""

    name: str
    latex: str
    text: str


@dataclass(frozen=True)
class Equation:
    """A quantity: its LaTeX left-hand side and one entry per component (one for a scalar, or
    for a quantity shown by its definition)."""

    name: str
    lhs: str
    entries: list[Entry]
    definition: bool = False

    @property
    def is_vector(self) -> bool:
        return len(self.entries) > 1

    @property
    def latex(self) -> str:
        """The whole equation in LaTeX; a vector as a column (bmatrix)."""
        if not self.is_vector:
            return f"{self.lhs} = {self.entries[0].latex}"
        rows = r" \\ ".join(e.latex for e in self.entries)
        return rf"{self.lhs} = \begin{{bmatrix}} {rows} \end{{bmatrix}}"


@dataclass(frozen=True)
class Section:
    title: str
    equations: list[Equation]
    step: int | None = None


def equations(design: Design) -> list[Section]:
    """The design's equations in reading order: filter quantities and regressor, the steps,
    the control law, the adaptation law (see the module docstring)."""
    builder = _Builder(design)
    in_steps = {q.name for step in design.steps for q in step.quantities.values()}
    shared = [q for q in design.named.values() if q.name not in in_steps | {"u_k", "tau"}]
    sections = [Section("K-filter quantities and regressor", [builder.formula(q) for q in shared])]
    for step in design.steps:
        eqs = [builder.step_equation(step.i, key, step.quantities[key])
               for key in STEP_ORDER if key in step.quantities]  # fmt: skip
        sections.append(Section(f"Step {step.i}", eqs, step=step.i))
    sections.append(Section("Control law", [builder.formula(design.named["u_k"])]))
    sections.append(Section("Adaptation", [builder.formula(design.named["tau"]),
                                           _projection()]))  # fmt: skip
    return sections


class _Builder:
    """The LaTeX spelling of every named quantity and input, and the formulas in those."""

    def __init__(self, design: Design) -> None:
        self.design = design
        self.latex_names: dict[sympy.Symbol, str] = {
            symbol: input_latex(symbol.name)
            for symbols in design.inputs.groups().values() for symbol in symbols
        }  # fmt: skip
        where = {q.name: (key, step.i) for step in design.steps
                 for key, q in step.quantities.items()}  # fmt: skip
        for q in design.named.values():
            key, i = where.get(q.name, ("", 0))
            for j, entry in enumerate(q.entries):
                if isinstance(entry, sympy.Symbol) and entry.name == q.entry_name(j):
                    self.latex_names[entry] = _entry_latex(q, j, key, i)

    def entry(self, q: Quantity, j: int) -> Entry:
        expr = self.design.expression(q.name, j)
        return Entry(q.entry_name(j), sympy.latex(expr, symbol_names=self.latex_names),
                     sympy.sstr(expr))

    def formula(self, q: Quantity) -> Equation:
        return Equation(q.name, q.latex, [self.entry(q, j) for j in range(len(q.entries))])

    def step_equation(self, i: int, key: str, q: Quantity) -> Equation:
        if key == "D":
            latex = rf"\frac{{\partial \alpha_{{{i - 1}}}}}{{\partial y}}"
            text = f"d alpha_{i - 1} / d y"
        elif key == "beta":
            latex, text = self._beta(i)
        else:
            return self.formula(q)
        return Equation(q.name, q.latex, [Entry(q.name, latex, text)], definition=True)

    def _beta(self, i: int) -> tuple[str, str]:
        """beta_i = the known part of d alpha_{i-1}/dt, over the inputs alpha_{i-1} reads."""
        alpha = self.design.steps[i - 2].quantities["alpha"].entries[0]
        read = [leaf.name for leaf in self.design.program.leaves_of([alpha])]
        prev = f"alpha_{i - 1}"
        latex = [rf"D_{{{i}}} \left(\xi_2 + \omega^T \hat\theta\right)"] if "y" in read else []
        text = [f"D_{i}*(xi_2 + omega^T theta_hat)"] if "y" in read else []
        for vector, tex in (("eta", r"\eta"), ("lambda", r"\lambda")):
            if any(re.fullmatch(rf"{vector}_\d+", r) for r in read):
                latex.append(rf"\frac{{\partial \alpha_{{{i - 1}}}}}{{\partial {tex}}} \dot{tex}")
                text.append(f"d {prev}/d {vector} . {vector}'")
        for j in sorted({int(m[1]) for r in read if (m := re.fullmatch(r"psi_(\d+)_\d+", r))}):
            latex.append(rf"\frac{{\partial \alpha_{{{i - 1}}}}}{{\partial \Psi_{{{j}}}}} "
                         rf"\dot\Psi_{{{j}}}")  # fmt: skip
            text.append(f"d {prev}/d psi_{j} . psi_{j}'")
        for base in ("u", "yr"):
            orders = sorted(int(r[len(base) + 1:]) for r in read if re.fullmatch(rf"{base}_\d+", r))
            for j in orders:
                wrt, nxt = input_latex(f"{base}_{j}"), input_latex(f"{base}_{j + 1}")
                latex.append(rf"\frac{{\partial \alpha_{{{i - 1}}}}}{{\partial {wrt}}} {nxt}")
                text.append(f"d {prev}/d {base}_{j} * {base}_{j + 1}")
        return " + ".join(latex), " + ".join(text)


def input_latex(name: str) -> str:
    """LaTeX of a contract input name (eta_1 -> \\eta_{1}, yr_2 -> y_r^{(2)}, ...)."""
    for pattern, repl in _INPUT_LATEX:
        if re.fullmatch(pattern, name):
            return re.sub(pattern, repl, name)
    return name


def _entry_latex(q: Quantity, j: int, key: str, step: int) -> str:
    """LaTeX of entry j: \\phi_{1} -> \\phi_{1,j}, \\omega -> \\omega_{j}; a scalar as is."""
    if not q.is_vector:
        return q.latex
    if key == "dalpha_dtheta":
        return rf"\frac{{\partial \alpha_{{{step - 1}}}}}{{\partial \hat\theta_{{{j}}}}}"
    match = re.fullmatch(r"(.*)_\{([^{}]*)\}", q.latex)
    return rf"{match[1]}_{{{match[2]},{j}}}" if match else rf"{q.latex}_{{{j}}}"


def _projection() -> Equation:
    latex = (r"\begin{cases} 0 & \text{if } (\hat\theta_j \ge \theta_{\max,j} \text{ and } "
             r"\Gamma_j \tau_j > 0) \text{ or } (\hat\theta_j \le \theta_{\min,j} \text{ and } "
             r"\Gamma_j \tau_j < 0) \\ \Gamma_j \tau_j & \text{otherwise} \end{cases}")  # fmt: skip
    text = ("0 if (theta_hat_j >= theta_max_j and gamma_j*tau_j > 0) or "
            "(theta_hat_j <= theta_min_j and gamma_j*tau_j < 0), else gamma_j*tau_j")  # fmt: skip
    return Equation("theta_hat_dot", r"\dot{\hat\theta}_j", [Entry("theta_hat_dot_j", latex, text)],
                    definition=True)  # fmt: skip

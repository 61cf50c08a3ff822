"""equations.md and the equations model behind it (also used by ``darcgen show``)."""

from __future__ import annotations

import re

import pytest
from emit_support import DISTURBED, design

from darcgen.emit import build_programs, render
from darcgen.emit.equations import equations, input_latex
from darcgen.shape import Shape

SHAPE = Shape(4, 1, 3)


@pytest.fixture(scope="module")
def md() -> str:
    return render(design(SHAPE), "vcm_k3", "md")["equations.md"]


def _blocks(md: str) -> list[str]:
    assert md.count("$$") % 2 == 0
    return re.findall(r"\$\$\n(.*?)\n\$\$", md, flags=re.S)


def test_every_step_shows_its_quantities(md):
    lhs = [block.split(" = ", 1)[0] for block in _blocks(md)]
    for i in range(1, SHAPE.nsteps + 1):
        for name in (f"z_{{{i}}}", rf"\alpha_{{{i}}}", rf"\phi_{{{i}}}", f"c_{{{i}}}",
                     f"h_{{{i}}}^2"):  # fmt: skip
            assert name in lhs, name
        assert f"## Step {i}" in md
    for i in range(2, SHAPE.nsteps + 1):
        assert rf"D_{{{i}}} = \frac{{\partial \alpha_{{{i - 1}}}}}{{\partial y}}" in md
        beta = next(b for b in _blocks(md) if b.startswith(rf"\beta_{{{i}}} = "))
        assert rf"D_{{{i}}} \left(\xi_2 + \omega^T \hat\theta\right)" in beta
        assert rf"\frac{{\partial \alpha_{{{i - 1}}}}}{{\partial \eta}} \dot\eta" in beta
    for name in (r"\mu_1", r"\xi_2", r"\omega", r"b_{\mathrm{low}}", "u^{(3)}", r"\tau",
                 r"\dot{\hat\theta}_j"):  # fmt: skip
        assert name in lhs, name


def test_formulas_are_in_terms_of_named_quantities(md):
    alpha_2 = next(b for b in _blocks(md) if b.startswith(r"\alpha_{2} = "))
    for used in (r"\beta_{2}", "z_{2}", r"\sigma_{2}"):
        assert used in alpha_2
    sigma_2 = next(b for b in _blocks(md) if b.startswith(r"\sigma_{2} = "))
    for used in ("D_{2}", r"\varpi_{2,0}", r"\omega_{0}"):
        assert used in sigma_2
    assert max(len(b) for b in _blocks(md)) < 2000  # nothing is expanded
    law = next(b for b in _blocks(md) if b.startswith("u^{(3)} = "))
    assert law.startswith(r"u^{(3)} = \alpha_{4}")


def test_op_counts_and_layout_tables(md):
    for fn, program in build_programs(design(SHAPE)).items():
        assert f"| `{fn}` | " in md and f"| {program.op_count} |\n" in md
    for part in SHAPE.state_slices:
        if SHAPE.state_slices[part].stop > SHAPE.state_slices[part].start:
            assert f"| `{part}` |" in md
    for key, sl in SHAPE.param_slices.items():
        span = str(sl.start) if sl.stop - sl.start == 1 else f"{sl.start}..{sl.stop - 1}"
        assert f"| {span} | `{key}` |" in md
    assert "| `yr` | 5 |" in md and "`q`" not in md


def test_disturbance_model_appears_when_p_positive():
    md = render(design(DISTURBED), "dist", "md")["equations.md"]
    assert "| `psi` |" in md and "| `d_lambda` |" in md and "| `q` | 1 |" in md
    assert r"\dot\Psi_j = A_0 \Psi_j + F q_j" in md
    assert r"\frac{\partial \alpha_{1}}{\partial \Psi_{1}} \dot\Psi_{1}" in md


def test_sections_and_text_forms():
    sections = equations(design(Shape(2, 1, 1)))
    assert [s.title for s in sections] == [
        "K-filter quantities and regressor", "Step 1", "Step 2", "Control law", "Adaptation",
    ]  # fmt: skip
    step1 = {eq.name: eq for eq in sections[1].equations}
    assert step1["z_1"].entries[0].text == "y - yr_0"
    assert [e.name for e in step1["phi_1"].entries] == [f"phi_1_{j}" for j in range(4)]
    assert step1["phi_1"].entries[0].text == "omega_0"  # first name wins
    assert step1["phi_1"].latex.startswith(r"\phi_{1} = \begin{bmatrix} \omega_{0} \\ ")
    step2 = {eq.name: eq for eq in sections[2].equations}
    assert step2["D_2"].definition and step2["D_2"].entries[0].text == "d alpha_1 / d y"
    assert not step2["alpha_2"].definition


@pytest.mark.parametrize(("name", "latex"), [
    ("eta_3", r"\eta_{3}"), ("psi_1_2", r"\Psi_{1,2}"), ("theta_hat_4", r"\hat\theta_{4}"),
    ("u_0", "u"), ("u_2", "u^{(2)}"), ("yr_0", "y_r"), ("yr_3", "y_r^{(3)}"),
    ("k_obs_1", "k_{1}"), ("theta_min_0", r"\theta_{\min,0}"), ("gamma_2", r"\Gamma_{2}"),
    ("d_lambda_0", r"d^{\Lambda}_{0}"), ("d_2", "d_{2}"), ("delta", r"\delta"), ("y", "y"),
])  # fmt: skip
def test_input_latex(name, latex):
    assert input_latex(name) == latex


def test_design_exposes_law_program_and_expressions():
    d = design(Shape(2, 1, 1))
    assert d.law == d.expression("u_k") and {s.name for s in d.law.free_symbols} == {"alpha_2"}
    alpha_2 = d.expression("alpha_2")
    assert {"beta_2", "z_2", "sigma_2"} <= {s.name for s in alpha_2.free_symbols}
    sigma_2 = {s.name for s in d.expression("sigma_2").free_symbols}
    assert {"D_2", "varpi_2_0"} <= sigma_2
    # kappa_2's norm: the b_m entry of the gradient by name, the a-entries' common factor out
    assert "dalpha_1_dtheta_2" in sigma_2 and "dalpha_1_dtheta_0" not in sigma_2
    order = [s.name for s, _ in d.assignments]
    assert order.index("z_1") < order.index("alpha_1") < order.index("D_2") < order.index("alpha_2")
    bound = dict(d.assignments)
    assert all(s in bound or not d.program.is_bound(s)  # shallow: over earlier symbols only
               for _, e in d.assignments for s in e.free_symbols)
    assert all(order.index(s.name) < order.index(t.name)
               for t, e in d.assignments for s in e.free_symbols if s in bound)

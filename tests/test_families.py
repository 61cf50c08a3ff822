"""Monte Carlo families as data (darcgen.analysis.families and the case file's [family]).

Every member is decomposed again into its modes and compared with the factors that made it:
sampled factors must lie in their ranges, listed ones must come back exactly (to rounding), a
rigid body must keep its double integrator, and a seed must reproduce its members.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from test_reduction_split import CASE as RIGID_CASE

from darcgen.analysis.families import Family, Member, modal_form
from darcgen.cases import parse
from darcgen.exceptions import CaseError, ParameterError
from darcgen.plant import modal_sum
from darcgen.reduction import additive_split

#: A rigid body, three resonances (rad/s) and, through the product, a real pole.
RIGID = modal_sum([1.0, -0.5, 0.3, 0.2], [0.0, 50.0, 120.0, 300.0], [0.0, 0.02, 0.01, 0.015])
REAL = control.ss(control.tf([1000.0], [1.0, 10.0]) * control.tf([1.0], [1.0, 20.0, 400.0]))


def natural(form):
    """(omega, zeta, residue) of each stable mode of a ModalForm, by natural frequency."""
    p = form.poles
    omega = np.abs(p)
    zeta = np.where(p.imag > 0, -p.real / omega, 1.0)
    return omega, zeta, form.residues


def rigid_gain(sys) -> float:
    """A_0 of the rigid part A_0 / s^2 (s^2 G_u(s) at any s; checked constant)."""
    g_u, _ = additive_split(sys)
    w = np.array([0.3, 3.0, 30.0])
    vals = (1j * w) ** 2 * control.frequency_response(g_u, w).complex.ravel()
    np.testing.assert_allclose(vals, vals[0], rtol=1e-10)
    assert abs(vals[0].imag) <= 1e-10 * abs(vals[0])
    return float(vals[0].real)


def test_modal_form_counts_rigid_body_and_real_poles():
    form = modal_form(RIGID)
    assert form.rigid is not None and form.count == 4
    np.testing.assert_allclose(natural(form)[0], [50.0, 120.0, 300.0], rtol=1e-12)
    assert form.describe() == "a rigid-body part and 3 resonances"
    real = modal_form(REAL)
    assert real.rigid is None and real.count == 2
    np.testing.assert_allclose(natural(real)[0], [10.0, 20.0], rtol=1e-12)
    assert real.describe() == "1 resonance and 1 real pole"


def test_unperturbed_member_is_the_plant():
    w = np.logspace(-1, 3, 50)
    for sys in (RIGID, REAL):
        same = modal_form(sys).perturbed(1.0, 1.0, 1.0)
        np.testing.assert_allclose(control.frequency_response(same, w).complex,
                                   control.frequency_response(sys, w).complex,
                                   rtol=1e-11)  # fmt: skip


#: An integrator, an unstable pole at +2 and a stable one at -3 rad/s: 3 / (s (s - 2) (s + 3)).
GROWING = control.ss(control.tf([3.0], [1.0, 1.0, -6.0, 0.0]))


def test_an_unstable_pole_is_a_mode_the_family_moves():
    """A pole right of the axis (a magnetic levitation's) is a mode of its own, after the axis
    part and before the stable ones, and the frequency factor moves it as it moves a stable
    pole, keeping its residue; it was part of mode 0 with the integrator, 'natural frequency
    0', so no family member moved the maglev's +44.3 rad/s."""
    form = modal_form(GROWING)
    assert form.count == 3 and form.describe() == "a rigid-body part and 1 unstable mode and " \
                                                  "1 real pole"  # fmt: skip
    w = np.logspace(-1, 2, 40)
    np.testing.assert_allclose(control.frequency_response(form.perturbed(1.0, 1.0, 1.0),
                                                          w).complex,
                               control.frequency_response(GROWING, w).complex, rtol=1e-11)
    moved = form.perturbed([1.0, 1.5, 1.0], 1.0, [1.0, 2.0, 1.0])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(moved.A).real), [-3.0, 0.0, 3.0],
                               atol=1e-9)  # fmt: skip
    again = modal_form(moved)  # stored mirrored: the pole -p, the residue -R
    np.testing.assert_allclose(-again.growing, [3.0], rtol=1e-12)
    np.testing.assert_allclose(-again.growing_residues, [0.6], rtol=1e-10)  # 3 / (2 5), doubled
    integrator = 1j * control.frequency_response(again.rigid, [1.0]).complex.ravel()[0]
    assert integrator == pytest.approx(-0.5, rel=1e-10)  # 3 / ((0 - 2) (0 + 3)), kept


RANGES = Family("modal", frequency=((1.0, 1.0), (0.98, 1.025), (0.9, 1.1), (0.95, 1.05)),
                damping=((0.5, 2.0),), gain=((-1.0, 1.2),))  # fmt: skip


def test_sampled_members_lie_in_their_ranges():
    form = modal_form(RIGID)
    omega, zeta, res = natural(form)
    lo_f, hi_f = np.array(RANGES.frequency[1:]).T
    for index in range(40):
        member = RANGES.modal_member(form, index, np.random.default_rng([7, index]))
        new = modal_form(member)
        w2, z2, r2 = natural(new)
        f = w2 / omega
        assert np.all((lo_f * (1 - 1e-12) <= f) & (f <= hi_f * (1 + 1e-12))), f
        z = z2 / zeta
        assert np.all((0.5 * (1 - 1e-9) <= z) & (z <= 2.0 * (1 + 1e-9))), z
        g = (r2 / res).real  # residues scale by the gain factor, kept under frequency changes
        np.testing.assert_allclose((r2 / res).imag, 0.0, atol=1e-9)
        assert np.all((-1.0 - 1e-9 <= g) & (g <= 1.2 + 1e-9)), g
        assert -1.0 - 1e-9 <= rigid_gain(member) <= 1.2 + 1e-9


def test_draws_spread_over_the_ranges():
    """Not a degenerate draw: the factors of 200 members reach near both ends of each range."""
    form = modal_form(RIGID)
    members = [RANGES.modal_member(form, i, np.random.default_rng([1, i])) for i in range(200)]
    f = np.array([natural(modal_form(m))[0] / natural(form)[0] for m in members])
    assert f[:, 0].min() < 0.985 and f[:, 0].max() > 1.02


LISTED = Family("modal", members=(
    Member((1.0, 0.98, 1.025, 1.0), (1.0, 0.5, 2.0, 1.0), (1.1, -1.0, 1.2, 0.8), 1.05),
    Member((), (), (), 0.95),
))  # fmt: skip


def test_listed_members_are_reproduced_exactly():
    form = modal_form(RIGID)
    omega, zeta, res = natural(form)
    first = LISTED.modal_member(form, 0, np.random.default_rng(123))
    again = LISTED.modal_member(form, 0, np.random.default_rng(456))  # no sampling: rng unused
    for k in "ABCD":
        np.testing.assert_array_equal(np.asarray(getattr(first, k)), np.asarray(getattr(again, k)))
    w2, z2, r2 = natural(modal_form(first))
    np.testing.assert_allclose(w2 / omega, [0.98, 1.025, 1.0], rtol=1e-12)
    np.testing.assert_allclose(z2 / zeta, [0.5, 2.0, 1.0], rtol=1e-9)
    np.testing.assert_allclose(r2 / res, np.array([-1.0, 1.2, 0.8]) * 1.05, rtol=1e-9)
    assert rigid_gain(first) == pytest.approx(1.1 * 1.05, rel=1e-10)
    second = LISTED.modal_member(form, 1, np.random.default_rng(0))
    w = np.logspace(-1, 3, 30)
    np.testing.assert_allclose(control.frequency_response(second, w).complex,
                               0.95 * control.frequency_response(RIGID, w).complex,
                               rtol=1e-11)  # fmt: skip
    assert LISTED.size == 2 and RANGES.size is None
    with pytest.raises(ParameterError, match="no member 2"):
        LISTED.modal_member(form, 2, np.random.default_rng(0))


def test_rigid_body_member_keeps_its_double_integrator():
    form = modal_form(RIGID)
    member = form.perturbed([1.3, 0.9, 1.1, 1.0], [5.0, 1.0, 1.0, 1.0], [0.7, 1.0, 1.0, 1.0])
    g_u, _ = additive_split(member)
    assert g_u.nstates == 2
    np.testing.assert_array_equal(np.linalg.eigvals(np.asarray(g_u.A)), 0.0)
    assert rigid_gain(member) == pytest.approx(0.7, rel=1e-12)  # frequency, damping: no effect


def test_seeds_reproduce():
    form = modal_form(RIGID)
    a = RANGES.modal_member(form, 3, np.random.default_rng([5, 3]))
    b = RANGES.modal_member(form, 3, np.random.default_rng([5, 3]))
    c = RANGES.modal_member(form, 3, np.random.default_rng([6, 3]))
    assert all(np.array_equal(np.asarray(getattr(a, k)), np.asarray(getattr(b, k))) for k in "ABCD")
    assert not np.array_equal(np.asarray(a.C), np.asarray(c.C))


def test_per_mode_length_is_checked():
    bad = Family("modal", frequency=((1.0, 1.0), (0.9, 1.1)))
    with pytest.raises(ParameterError, match="frequency has 2 per-mode entries, but the plant "
                                             "has 4 modes .a rigid-body part and 3 resonances"):
        bad.modal_member(modal_form(RIGID), 0, np.random.default_rng(0))


#: The rigid body + resonance case of test_reduction_split, with a seed of its own.
CASE = RIGID_CASE.replace("dt = 1.0e-6\n", "dt = 1.0e-6\nseed = 3\n")


def test_case_family_ranges_are_factors_of_the_file_changes():
    case = parse(CASE + """
[family]
kind = "modal"
frequency = [[0.0, 0.0], [-0.02, 0.025]]
damping = [0.5, 2.0]
gain = [-2.0, 0.2]
loop_gain = 0.05
""", "f.toml")  # fmt: skip
    fam = case.family
    assert fam.frequency == ((1.0, 1.0), (0.98, 1.025))
    assert fam.damping == ((0.5, 2.0),) and fam.gain == ((-1.0, 1.2),)
    assert fam.loop_gain == (0.95, 1.05)
    model = case.build()
    assert all(np.array_equal(np.asarray(model.plant_sample(4).C),
                              np.asarray(model.plant_sample(4).C)) for _ in range(2))  # fmt: skip
    first = model.plant_sample(0)
    assert first.nstates == 4  # the truth's structure (rigid body + resonance), not the design's


def test_case_listed_members():
    case = parse(CASE + """
[family]
kind = "modal"
[[family.member]]
frequency = [0.0, 0.02]
gain = [0.1, -2.0]
[[family.member]]
loop_gain = -0.05
""", "m.toml")  # fmt: skip
    assert case.family.members == (Member((1.0, 1.02), (), (1.1, -1.0), 1.0),
                                   Member((), (), (), 0.95))  # fmt: skip
    model = case.build()
    member = model.plant_sample(0)
    # in internal units the rigid body is 1 um/V/ms^2; the member's is 1.1 times that
    g_u, _ = additive_split(member)
    w = np.array([0.1, 1.0])
    np.testing.assert_allclose((1j * w) ** 2 * control.frequency_response(g_u, w).complex.ravel(),
                               1.1, rtol=1e-10)  # fmt: skip


def test_case_box_family_with_loop_gain():
    case = parse(CASE + '\n[family]\nkind = "box"\nloop_gain = [-0.1, 0.0]\n', "b.toml")
    model = case.build()
    base = parse(CASE, "b0.toml").build()
    for i in range(5):
        scaled, plain = model.plant_sample(i), base.plant_sample(i)
        np.testing.assert_array_equal(np.asarray(scaled.A), np.asarray(plain.A))
        nonzero = np.asarray(plain.C) != 0
        k = np.asarray(scaled.C)[nonzero] / np.asarray(plain.C)[nonzero]
        np.testing.assert_array_equal(np.asarray(scaled.C)[~nonzero], 0.0)
        assert np.allclose(k, k[0], rtol=1e-15) and 0.9 <= k[0] <= 1.0


@pytest.mark.parametrize(("extra", "rule"), [
    ('\n[family]\nkind = "modal"\nfrequency = [0.02, -0.02]\n',
     "[family].frequency: the range must have lo <= hi"),
    ('\n[family]\nkind = "modal"\nfrequency = [-1.0, 0.0]\n', "[family].frequency: must be > -1"),
    ('\n[family]\nkind = "modal"\ndamping = [0.0, 2.0]\n', "[family].damping: must be > 0"),
    ('\n[family]\nkind = "box"\ngain = [0.0, 0.1]\n',
     "[family].gain: only belongs to kind = 'modal'"),
    ('\n[family]\nkind = "modal"\ngain = [0.0, 0.1]\n[[family.member]]\ngain = [0.0, 0.0]\n',
     "[family].gain: give either ranges or listed [[family.member]] tables, not both"),
    ('\n[family]\nkind = "modal"\n[[family.member]]\ngian = [0.0]\n',
     "[family.member[0]].gian: unknown key (did you mean 'gain'?)"),
    ('\n[family]\nkind = "modal"\nmember = 0\n', "[family].member: must be a list of tables"),
])
def test_case_family_errors(extra, rule):
    with pytest.raises(CaseError) as exc:
        parse(CASE + extra, "bad.toml")
    assert rule in str(exc.value)


def test_case_family_and_simulation_family_conflict():
    text = CASE.replace("seed = 3", 'seed = 3\nfamily = "modal"') + '\n[family]\nkind = "box"\n'
    with pytest.raises(CaseError, match=r"\[simulation\].family: the case has a \[family\]"):
        parse(text, "c.toml")


def test_case_per_mode_length_error_names_the_table():
    model = parse(CASE + '\n[family]\nkind = "modal"\ngain = [[0, 0], [0, 0], [0, 0]]\n',
                  "l.toml").build()  # fmt: skip
    with pytest.raises(CaseError, match=r"l.toml: \[family\]: gain has 3 per-mode entries, "
                                        r"but the plant has 2 modes"):
        model.plant_sample(0)

"""The disturbance basis (darcgen.simulation.signals) and its path through case files: q(t),
the exact D(s)/A(s) response, and method.md section 5.1's K-filter identity in a case's closed
loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from closed_loop import state_estimate
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from test_case import BASE, BASIS_EDITS, BASIS_TABLE, case_text

from darcgen.cases import load, parse
from darcgen.cases.runs import metrics, run
from darcgen.exceptions import ParameterError
from darcgen.pipeline import build_controller
from darcgen.plant import observer_form
from darcgen.simulation import simulate
from darcgen.simulation.signals import Basis, LambdaResponse

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "cases"
BASIS = Basis((("constant", 0.0), ("sin", 3.0), ("cos", 1.3)), t_on=0.7)


def test_generator_reproduces_the_signals() -> None:
    S, H, e0 = BASIS.generator()
    t = np.linspace(0.7, 9.0, 17)
    from_generator = np.array([H @ expm(S * (tj - 0.7)) @ e0 for tj in t]).T
    np.testing.assert_allclose(from_generator, BASIS(t), atol=1e-12)
    assert np.all(BASIS(np.array([0.0, 0.69])) == 0.0)
    assert BASIS(2.0).shape == (3,)


def test_unknown_kind_is_refused() -> None:
    with pytest.raises(ParameterError, match="basis kind must be one of constant, cos, sin"):
        Basis((("tan", 1.0),))


def test_lambda_response_is_the_filtered_disturbance() -> None:
    """Against an independent integration of x' = A x + F Lambda(t), y = x_1 (observer form)."""
    a, d, sigma = (2.0, 3.0, 1.5), (0.5, 1.0), (0.4, -1.2, 0.8)
    response = LambdaResponse(a, d, sigma, BASIS)
    A, F, C = observer_form(a, d)
    t = np.linspace(0.0, 10.0, 201)
    after = t[t >= 0.7]
    sol = solve_ivp(lambda s, x: A @ x + F[:, 0] * np.dot(sigma, BASIS(s)), (0.7, 10.0),
                    np.zeros(3), t_eval=after, rtol=1e-12, atol=1e-13, method="DOP853")  # fmt: skip
    y = response(t)
    assert np.max(np.abs(y)) > 0.1
    np.testing.assert_allclose(y[t >= 0.7], (C @ sol.y)[0], atol=1e-9)
    assert np.all(y[t < 0.7] == 0.0)
    assert response(np.array([[1.0, 2.0]])).shape == (1, 2)


def test_basis_case_builds() -> None:
    model = parse(case_text(BASIS_EDITS, BASIS_TABLE), "t.toml").build()
    shape = model.shape
    assert shape.tag == "n2r2k0p2l0" and shape.ntheta == 5
    P, sl = model.P, shape.param_slices
    assert P[sl["d_lambda"]].tolist() == [0.5]
    assert P[sl["theta_min"]][-2:].tolist() == [-1.0, -1.0]
    assert model.x0()[shape.state_slices["theta_hat"]][-2:].tolist() == [0.0, 0.0]
    basis = model.basis()
    assert basis is not None and basis.t_on == pytest.approx(1.0)
    assert basis.terms[1] == ("sin", pytest.approx(2 * np.pi * 0.3))


def test_k_filter_identity_through_a_case() -> None:
    """With the truth's theta and sigma, x_hat_1 of the K-filters equals the measured y: the
    case's q(t), D(s) and the plant's D(s)/A(s) Lambda are one and the same model."""
    text = case_text({**BASIS_EDITS, "dt = 0.01": "dt = 0.001"},
                     BASIS_TABLE.replace("t_on = 1.0", "t_on = 0.0"), base=BASE)  # fmt: skip
    model = parse(text, "t.toml").build()
    shape, sim = model.shape, model.simulation()
    res = simulate(model.truth, build_controller(shape, "basis"), model.P, sim.horizon,
                   sim.step, mode="continuous", reference=model.reference().signal(shape.nyr),
                   disturbance=model.basis(), output_disturbance=model.output_disturbance(),
                   x0=model.x0(), record_x=True)  # fmt: skip
    assert res.stable and res.x is not None
    theta = np.concatenate([model.theta[: shape.ntheta - shape.p], [0.4, -0.2]])
    k_obs = model.P[shape.param_slices["k_obs"]]
    y_hat = np.array([state_estimate(shape, x, theta, k_obs)[0] for x in res.x.T])
    lam = model.output_disturbance()(res.time)
    assert np.max(np.abs(lam)) > 0.05 * np.max(np.abs(res.y))  # the disturbance matters
    assert np.max(np.abs(res.y - y_hat)) <= 1e-6 * np.max(np.abs(res.y))


def test_sigma_adaptation_cancels_the_stage_bias() -> None:
    """examples/cases/stage.toml: the cable force is learnt (sigma_hat -> sigma) and cancelled;
    without adaptation of sigma the same loop keeps a steady error."""
    text = (EXAMPLES / "stage.toml").read_text()
    model = load(EXAMPLES / "stage.toml").build()
    frozen = parse(text.replace("0.0, 100.0]", "0.0, 0.0]"), "stage.toml").build()
    learnt, fixed = (metrics(m, run(m)) for m in (model, frozen))
    res = run(model)
    sigma = model.case.basis.sigma[0]
    assert res.theta_hat[-1, -1] == pytest.approx(sigma, rel=0.02)
    assert learnt["e_F"] is not None and fixed["e_F"] is not None
    assert learnt["e_F"] < 0.01 * fixed["e_F"]

"""The exact step's linear update (method.md §11) against the continuous K-filters and u-chain
driven by the same piecewise-constant inputs, integrated by scipy at rtol 1e-13."""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.integrate
from emit_support import DISTURBED, inputs, module, relative_error

from darcgen.discretization import (
    check_method,
    discrete_slices,
    discretization,
    nd,
    step_discretization,
)
from darcgen.emit import c99_backend
from darcgen.exceptions import ParameterError
from darcgen.shape import Shape

SHAPES = [Shape(2, 1, 0), Shape(4, 1, 1), Shape(4, 1, 3), DISTURBED]
IDS = [s.tag for s in SHAPES]


def _linear_rhs(shape: Shape, P: np.ndarray, y: float, q: np.ndarray, drive: float):
    """d/dt of [eta, lambda, psi, u-chain] (method.md §2, §3.3) with y, q and the law's output
    (u for k = 0, u^(k) for k >= 1) held."""
    n, k, sl = shape.n, shape.k, shape.state_slices
    k_obs = P[shape.param_slices["k_obs"]]
    F = np.zeros(n)
    if shape.p:
        F[n - shape.l - 1 :] = P[shape.param_slices["d_lambda"]]

    def a0(w: np.ndarray) -> np.ndarray:
        return -k_obs * w[0] + np.append(w[1:], 0.0)

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        out = np.zeros_like(x)
        out[sl["eta"]] = a0(x[sl["eta"]])
        out[sl["eta"].stop - 1] += y
        chain = x[sl["u_chain"]]
        out[sl["lambda"]] = a0(x[sl["lambda"]])
        out[sl["lambda"].stop - 1] += chain[0] if k else drive
        for b in range(shape.p):
            psi = slice(sl["psi"].start + n * b, sl["psi"].start + n * (b + 1))
            out[psi] = a0(x[psi]) + F * q[b]
        if k:
            out[sl["u_chain"]] = np.append(chain[1:], drive)
        return out

    return rhs


@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_exact_step_equals_the_continuous_filters_over_several_samples(shape):
    """Five samples of the module's step from a random state with random y_j, q_j: eta, lambda,
    Psi and the u-chain equal the continuous filters driven by the same held y_j, q_j and the
    law value the step evaluated (rhs at x_j), to 1e-12 relative; theta_hat is its Euler step
    with the projected rate, clamped."""
    mod = module(shape)
    P, cases = inputs(shape)
    rng = np.random.default_rng(1)
    ts = 0.05
    D = discretization(shape, P, ts)
    sl, th = shape.state_slices, shape.state_slices["theta_hat"]
    linear = np.r_[sl["eta"], sl["lambda"], sl["psi"], sl["u_chain"]]
    x = cases[0].x.copy()
    lo, hi = P[shape.param_slices["theta_min"]], P[shape.param_slices["theta_max"]]
    for _ in range(5):
        y, yr, q = float(rng.uniform(-1, 1)), rng.uniform(-1, 1, shape.nyr), rng.uniform(
            -1, 1, shape.nq)
        xdot, u, _ = mod.rhs(x, y, yr, q, P)
        drive = xdot[sl["u_chain"].stop - 1] if shape.k else u
        sol = scipy.integrate.solve_ivp(_linear_rhs(shape, P, y, q, drive), (0.0, ts), x,
                                        method="DOP853", rtol=1e-13, atol=1e-16)  # fmt: skip
        want = sol.y[:, -1]
        x_next, u_step = mod.step(x, y, yr, q, P, D)
        assert u_step == u
        assert relative_error(x_next[linear], want[linear]) <= 1e-12
        np.testing.assert_array_equal(x_next[th], np.clip(x[th] + ts * xdot[th], lo, hi))
        x = x_next


@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_the_matrices_are_the_zoh_of_their_blocks(shape):
    """a + I is expm(M ts) of each block and g its input column's integral: checked by the
    semigroup property (two half samples compose to one sample), which a wrong M, sign or
    scaling of ts breaks."""
    P, _ = inputs(shape)
    full, half = discretization(shape, P, 0.2), discretization(shape, P, 0.1)
    sl = discrete_slices(shape)
    assert full.shape == (nd(shape),) and full[sl["ts"]][0] == 0.2
    for a_key, g_keys in (("a_eta", ("g_eta", "g_psi")), ("a_lam", ("g_lam",))):
        size = sl[a_key].stop - sl[a_key].start
        m = int(round(np.sqrt(size)))
        e_full = full[sl[a_key]].reshape(m, m) + np.eye(m)
        e_half = half[sl[a_key]].reshape(m, m) + np.eye(m)
        np.testing.assert_allclose(e_half @ e_half, e_full, rtol=1e-12, atol=1e-14)
        for g_key in (g for g in g_keys if g in sl):
            composed = e_half @ half[sl[g_key]] + half[sl[g_key]]
            np.testing.assert_allclose(composed, full[sl[g_key]], rtol=1e-12, atol=1e-15)


def test_batched_parameters_give_one_discretization_per_column():
    shape = Shape(4, 1, 1)
    P, _ = inputs(shape)
    P2 = P.copy()
    P2[shape.param_slices["k_obs"]] *= 2.0
    D = discretization(shape, np.stack([P, P2], axis=1), 0.1)
    np.testing.assert_array_equal(D[:, 0], discretization(shape, P, 0.1))
    np.testing.assert_array_equal(D[:, 1], discretization(shape, P2, 0.1))
    assert not np.array_equal(D[:, 0], D[:, 1])


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_a_bad_sample_period_is_refused_and_the_step_gets_a_nan_d(bad):
    shape = Shape(2, 1, 0)
    P, _ = inputs(shape)
    with pytest.raises(ParameterError, match="sample period"):
        discretization(shape, P, bad)
    assert np.all(np.isnan(step_discretization(shape, P, bad)))


def test_unknown_step_method_is_refused():
    assert check_method("rk4") == "rk4"
    with pytest.raises(ParameterError, match="exact, rk4"):
        check_method("euler")


def _case_with(tmp_path, method: str):
    """vcm_firmware.toml (its sampled gains), 4 ms, with ``[simulation].step_method``."""
    from darcgen.cases import CASES_DIR

    text = (CASES_DIR / "vcm_firmware.toml").read_text()
    text = text.replace('extends = "vcm.toml"', f'extends = "{CASES_DIR / "vcm.toml"}"')
    text = text.replace("horizon = 0.020", "horizon = 0.004")
    text = text.replace('mode = "sampled"', f'mode = "sampled"\nstep_method = "{method}"')
    path = tmp_path / f"vcm_{method}.toml"
    path.write_text(text)
    return path


def test_case_file_picks_the_step_method_and_rejects_an_unknown_one(tmp_path, capsys):
    from darcgen.cases import load
    from darcgen.cli.main import main

    assert load(_case_with(tmp_path, "exact")).build().simulation().step_method == "exact"
    assert load(_case_with(tmp_path, "rk4")).build().simulation().step_method == "rk4"
    out = tmp_path / "out"
    assert main(["simulate", str(_case_with(tmp_path, "euler")), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "step_method" in err[0]
    assert "exact, rk4" in err[0] and not out.exists()


def test_the_case_run_uses_its_step_method(tmp_path):
    """Same case, the two methods: the runs differ (the exact step is not RK4), both stable."""
    from darcgen.cases import load, runs

    res = {m: runs.run(load(_case_with(tmp_path, m)).build()) for m in ("exact", "rk4")}
    assert all(r.stable for r in res.values())
    assert not np.allclose(res["exact"].u, res["rk4"].u)


@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_the_entries_the_unrolled_c_update_skips_are_zero_for_every_ts(shape):
    """The C step reads only the entries of a_lam that can be nonzero (a u-chain entry depends
    on neither lambda nor itself nor the entries before it): every other entry is exactly 0
    at any T, so the unrolled update equals the full matrix-vector product."""
    P, _ = inputs(shape)
    sl = discrete_slices(shape)
    rows = c99_backend.linear_update(shape, "v")
    read = {int(m) for _, late, early in rows
            for m in re.findall(r"D->a_lam\[(\d+)\]", " ".join(late + early))}  # fmt: skip
    skipped = sorted(set(range(sl["a_lam"].stop - sl["a_lam"].start)) - read)
    assert len(skipped) == shape.k * shape.n + shape.k * (shape.k + 1) // 2
    for ts in (1e-6, 0.05, 3.0, 40.0):
        a_lam = discretization(shape, P, ts)[sl["a_lam"]]
        assert np.all(a_lam[skipped] == 0.0)
    # every state the step advances linearly is written once, from its own block's entries
    targets = [t for t, _, _ in rows]
    linear = np.r_[shape.state_slices["eta"], shape.state_slices["lambda"],
                   shape.state_slices["psi"], shape.state_slices["u_chain"]]  # fmt: skip
    assert sorted(targets) == sorted(linear.tolist())

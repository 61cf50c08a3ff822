"""The output-error identifier (method.md §23): its ZOH map, the fit on exact and noisy samples,
its two tests, C equals NumPy, the guards, strict and sanitized C, and the runs it changes."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg

from darcgen.build.compiler import SANITIZE_FLAGS, STRICT_FLAGS
from darcgen.build.footprint import TARGETS
from darcgen.build.identifier import CIdentifier, NumpyIdentifier
from darcgen.cases import runs
from darcgen.cases.schema import load, parse
from darcgen.emit.identify import identify_files
from darcgen.exceptions import CaseError, ParameterError
from darcgen.identification import first_due, identifier_slices, identifier_vector, is_due
from darcgen.shape import Shape

ROOT = Path(__file__).resolve().parent.parent
CASE = ROOT / "darcgen" / "cases" / "vcm_identified.toml"
SHAPE = Shape(4, 2, 1, 0, 0)  # the VCM design's: 4 poles, 3 numerator coefficients
NAME = "tid"
#: A plant of the fit's structure: -a (4), b (3), then the removed zero's lag w = -1/z.
TRUTH = np.array([-0.64, -2.97, -1.26, -2.03, 0.975, 0.263, 2.019, 1.0 / 34.8])
RATE, TS = 2, 0.025


@pytest.fixture(scope="module")
def files() -> dict[str, str]:
    return identify_files(SHAPE, 1, NAME)


@pytest.fixture(scope="module")
def numpy_fit(files) -> NumpyIdentifier:
    return NumpyIdentifier.from_files(files, NAME)


def constants(sigma: float = 1e-3, margin: float = 0.5, center: np.ndarray | None = None,
              zero: float = -34.8 * 1.1) -> np.ndarray:  # fmt: skip
    """I for a box of +-20 % around ``center`` (default a point 5 % of the half width off the
    truth) and a prior lag of the zero ``zero``."""
    centre = TRUTH[:7] + 0.01 * np.abs(TRUTH[:7]) if center is None else center
    P = np.zeros(SHAPE.np)
    sl = SHAPE.param_slices
    P[sl["theta_min"]], P[sl["theta_max"]] = centre - 0.2 * abs(centre), centre + 0.2 * abs(centre)
    return identifier_vector(SHAPE, P, [zero], sigma, 1.5, margin, TS / RATE)


def samples(phi: np.ndarray, count: int = 200, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Exact samples of the model phi (scipy's ZOH of its transfer function) under a random
    staircase input, RATE values per sample."""
    b = np.convolve(phi[4:7], [phi[7], 1.0])
    sys = control.ss(control.tf(b, np.r_[1.0, -phi[:4]]))
    a, bb, c = (np.asarray(m) for m in (sys.A, sys.B, sys.C))
    e = scipy.linalg.expm(np.block([[a, bb], [np.zeros((1, 5))]]) * TS / RATE)
    u = np.repeat(np.random.default_rng(seed).standard_normal(count * RATE // 4), 4) * 100.0
    x, y = np.zeros(4), np.empty(count)
    for j in range(count):
        y[j] = (c @ x).item()
        for s in range(RATE):
            x = e[:4, :4] @ x + e[:4, 4] * u[j * RATE + s]
    return y, u


def test_the_zoh_map_is_scipys_exponential(files):
    """The emitted exponential (scaling and squaring of a degree-16 Taylor polynomial) against
    scipy's: to 1e-14 of its size up to a hold of 0.9 (the identifier's is Ts / M = 0.0125,
    1e-17 there), and to 1e-12 for long holds, whose 5 to 6 squarings each double the
    rounding (measured 1.3e-13)."""
    module = NumpyIdentifier.from_files(files, NAME).module
    rng = np.random.default_rng(3)
    phis = TRUTH + 0.3 * rng.standard_normal((5, 8)) * np.abs(TRUTH)
    for h, tol in ((0.0125, 1e-14), (0.1, 1e-14), (0.9, 1e-14), (3.0, 1e-12), (7.0, 1e-12)):
        ad, bd, _ = module._models(phis, h)
        for phi, a_i, b_i in zip(phis, ad, bd, strict=True):
            m = np.zeros((5, 5))
            m[0, :4], m[1:4, :3], m[0, 4] = phi[:4], np.eye(3), 1.0
            e = scipy.linalg.expm(m * h)
            scale = np.abs(e).max()
            assert np.abs(a_i - e[:4, :4]).max() <= tol * scale
            assert np.abs(b_i - e[:4, 4]).max() <= tol * scale


def test_exact_samples_give_the_plants_theta(numpy_fit):
    """With a negligible noise level the prior does not pull: the fit from the prior's mean is
    the plant's phi, and it is used (its theta clipped into the box, here inside it)."""
    y, u = samples(TRUTH)
    I = constants(sigma=1e-9)  # noqa: E741
    mean = I[identifier_slices(SHAPE, 1)["mean"]]
    status, phi, theta, mean_square = numpy_fit.fit(I, y, u, RATE, 12, mean)
    assert status == 0
    np.testing.assert_allclose(phi, TRUTH, rtol=1e-7)
    np.testing.assert_allclose(theta, TRUTH[:7], rtol=1e-7)
    assert mean_square < 1e-18 * np.mean(y**2)


def test_noise_in_the_samples_leaves_the_fit_unbiased(numpy_fit):
    """Noise of 1e-4 of the output's RMS on the samples (10 nm on a 100 um move), 20 draws: each
    fit is used, its residual is the noise (mean square within 35 % of sigma^2: 3.5 standard
    deviations of a 200-sample mean square), its model's
    noise-free response is within half the noise of the plant's, and the fits' mean is the
    truth within three standard errors: output error keeps the noise out of the regressors,
    where the ZOH model's least squares finds no usable fit (method.md §22.10)."""
    y, u = samples(TRUTH)
    sigma = 1e-4 * np.sqrt(np.mean(y**2))
    I = constants(sigma=sigma)  # noqa: E741
    sl = identifier_slices(SHAPE, 1)
    phis = []
    for seed in range(20):
        noisy = y + sigma * np.random.default_rng(seed).standard_normal(y.size)
        status, phi, _, mean_square = numpy_fit.fit(I, noisy, u, RATE, 4, I[sl["mean"]])
        assert status == 0 and 0.65 * sigma**2 < mean_square < 1.35 * sigma**2
        model_error = numpy_fit.module._pass(I, y, u, RATE, phi, False)[0]  # in sigma units
        assert np.sqrt(model_error / y.size) < 0.5
        phis.append(phi)
    phis = np.array(phis)
    error = np.abs(phis.mean(axis=0) - TRUTH)
    assert np.all(error <= 3 * phis.std(axis=0) / np.sqrt(len(phis)) + 1e-3 * I[sl["sd"]])


def test_a_residual_above_the_noise_or_a_fit_outside_the_box_is_not_used(numpy_fit):
    y, u = samples(TRUTH)
    sl = identifier_slices(SHAPE, 1)
    sigma = 1e-4 * np.sqrt(np.mean(y**2))
    noisy = y + 10 * sigma * np.random.default_rng(8).standard_normal(y.size)
    I = constants(sigma=sigma)  # noqa: E741
    status, phi, theta, _ = numpy_fit.fit(I, noisy, u, RATE, 4, I[sl["mean"]])
    assert (status, theta) == (1, None)  # ten times the noise it assumes
    assert np.all(np.isfinite(phi)) and not np.array_equal(phi, I[sl["mean"]])  # phi kept
    far = TRUTH[:7] * (1 + 0.9 * np.sign(TRUTH[:7]))  # the truth far outside the box
    I = constants(sigma=1e-9, center=far, margin=0.2)  # noqa: E741
    status, _, theta, mean_square = numpy_fit.fit(I, y, u, RATE, 12, I[sl["mean"]])
    assert (status, theta) == (1, None) and mean_square is not None


def test_bad_input_is_refused_and_a_non_finite_pass_resets_phi(numpy_fit, files, requires_cc):
    c_fit = CIdentifier.from_files(files, NAME, SHAPE, 1)
    y, u = samples(TRUTH, count=40)
    I = constants()  # noqa: E741
    mean = I[identifier_slices(SHAPE, 1)["mean"]]
    for fit in (numpy_fit, c_fit):
        bad = y.copy()
        bad[7] = np.nan
        status, phi, theta, mean_square = fit.fit(I, bad, u, RATE, 2, mean + 1e-3)
        assert (status, theta, mean_square) == (2, None, None)
        np.testing.assert_array_equal(phi, mean + 1e-3)  # untouched
        assert fit.fit(I, y, u, 0, 2, mean)[0] == 2  # rate 0
        assert fit.fit(I, y[:0], u, RATE, 2, mean)[0] == 2  # no sample
        status, phi, theta, _ = fit.fit(I, y * 1e300, u * 1e300, RATE, 2, mean + 1e-3)
        assert (status, theta) == (3, None)  # the squares overflow: back to the prior
        np.testing.assert_array_equal(phi, mean)
    for fit in (numpy_fit, c_fit):  # fewer inputs than the samples need (the C would overread)
        assert fit.fit(I, y, u[:10], RATE, 2, mean)[0] == 2


def test_c_equals_numpy(numpy_fit, files, cc, tmp_path):
    """The same fits in C (gcc and clang, -ffp-contract=off) and NumPy: the same status, and phi
    to 1e-6 of the prior's sd (measured: 4e-8). Not to 1e-12 as the controller: the normal
    equations' condition number is about 1e12 here (the prior keeps the least eigenvalue at 1,
    the data put the largest near 1e12), so another summation order moves an unconverged step
    by 1e-5 sd, and the converged fit carries the finite-difference sensitivities' rounding;
    this compares converged fits (10 steps)."""
    from darcgen.build.compiler import compile_shared, load_shared

    sources = {f: files[f] for f in (f"{NAME}_identify.h", f"{NAME}_identify.c")}
    lib = load_shared(compile_shared(sources, f"{NAME}_identify", cc=cc, cache=tmp_path))
    c_fit = CIdentifier(lib, NAME, SHAPE, 1)
    y, u = samples(TRUTH, seed=4)
    sl = identifier_slices(SHAPE, 1)
    for sigma in (1e-3, 1e-6):
        I = constants(sigma=sigma)  # noqa: E741
        got = c_fit.fit(I, y, u, RATE, 10, I[sl["mean"]])
        want = numpy_fit.fit(I, y, u, RATE, 10, I[sl["mean"]])
        assert got[0] == want[0] == 0
        assert np.abs((got[1] - want[1]) / I[sl["sd"]]).max() < 1e-6
        assert abs(got[3] - want[3]) <= 1e-6 * sigma**2  # the residuals are at rounding here


def _driver(files: dict[str, str], y: np.ndarray, u: np.ndarray, I: np.ndarray) -> str:  # noqa: E741, N803
    """A main that runs the fit on embedded data and prints the status and phi."""
    def array(name: str, values: np.ndarray) -> str:
        body = ", ".join(repr(float(v)) for v in values)
        return f"static const double {name}[{values.size}] = {{{body}}};"

    return "\n".join([
        "#include <stdio.h>", f'#include "{NAME}_identify.h"',
        array("Y", y), array("U", u), array("IV", I),
        "int main(void) {",
        f"    {NAME}_identifier I; double phi[{NAME.upper()}_ID_NPHI],",
        f"        theta[{NAME.upper()}_ID_NAB], ms = 0.0;",
        "    const double *src = IV; double *dst = (double *)(void *)&I; int i, status;",
        f"    for (i = 0; i < {NAME.upper()}_ID_NI; ++i) dst[i] = src[i];",
        f"    for (i = 0; i < {NAME.upper()}_ID_NPHI; ++i) phi[i] = I.mean[i];",
        f"    status = {NAME}_identify(&I, Y, U, {y.size}, {RATE}, 6, phi, theta, &ms);",
        '    printf("%d", status);',
        f'    for (i = 0; i < {NAME.upper()}_ID_NPHI; ++i) printf(" %.17g", phi[i]);',
        '    printf("\\n");', "    return 0;", "}", ""])


def test_strict_and_sanitized_c_runs_clean(numpy_fit, files, cc, tmp_path):
    """-std=c99 -Wall -Wextra -Wpedantic -Werror, then ASan + UBSan on a fit: it runs clean and
    gives the NumPy module's phi."""
    y, u = samples(TRUTH, count=60, seed=5)
    I = constants()  # noqa: E741
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "main.c").write_text(_driver(files, y, u, I))
    exe = tmp_path / "fit"
    cmd = [cc, *STRICT_FLAGS, *SANITIZE_FLAGS, "-o", str(exe), str(tmp_path / "main.c"),
           str(tmp_path / f"{NAME}_identify.c"), "-lm"]
    built = subprocess.run(cmd, capture_output=True, text=True)
    if built.returncode and ("sanitize" in built.stderr or "asan" in built.stderr.lower()):
        pytest.skip(f"{cc} cannot build sanitizer binaries")
    assert built.returncode == 0, built.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True)
    assert out.stderr == ""
    status, *phi = out.stdout.split()
    want = numpy_fit.fit(I, y, u, RATE, 6, I[identifier_slices(SHAPE, 1)["mean"]])
    assert int(status) == want[0]
    sd = I[identifier_slices(SHAPE, 1)["sd"]]
    assert np.abs((np.array(phi, dtype=float) - want[1]) / sd).max() < 1e-6


def test_it_cross_compiles_for_cortex_m(files, requires_arm, tmp_path):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    for target in ("cortex-m4f", "cortex-m7"):
        subprocess.run([requires_arm, *STRICT_FLAGS, "-O2", *TARGETS[target].flags, "-c",
                        str(tmp_path / f"{NAME}_identify.c"), "-o", str(tmp_path / "id.o")],
                       check=True, capture_output=True)  # fmt: skip


def test_it_fits_at_the_samples_the_window_and_the_grid_admit():
    due = [j for j in range(100) if is_due(j, 20, 60, 8, 24)]
    assert due == [24, 32, 40, 48, 56]
    assert first_due(20, 60, 8, 24) == 24 and first_due(25, 60, 8, 1) == 32
    assert first_due(4, 16, 40, 24) is None and first_due(41, 79, 40, 1) is None


def test_the_constants_refuse_what_the_fit_cannot_hold():
    P = np.zeros(SHAPE.np)
    sl = SHAPE.param_slices
    P[sl["theta_min"]], P[sl["theta_max"]] = TRUTH[:7] - 1, TRUTH[:7] + 1
    with pytest.raises(ParameterError, match="real negative"):
        identifier_vector(SHAPE, P, [complex(-30, 4)], 1e-3, 1.5, 0.5, 0.01)
    with pytest.raises(ParameterError, match="exceeds"):
        identifier_vector(SHAPE, P, [-30.0, -40.0], 1e-3, 1.5, 0.5, 0.01)
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ParameterError, match="sigma"):
            identifier_vector(SHAPE, P, [-30.0], bad, 1.5, 0.5, 0.01)


# -- the case file and the runs --------------------------------------------------------------


def test_the_identifier_table_is_checked_with_one_line_each():
    text = CASE.read_text()
    head, _ = text.split("[identifier]")
    for table, rule in (("noise = 0.0\nwindow = [0.0005, 0.005]", "noise"),
                        ("noise = 0.001\nwindow = [0.005, 0.0005]", "window"),
                        ("noise = 0.001\nwindow = [0.0, 1.0]", "window"),
                        ("noise = 0.001\nwindow = [0.0005, 0.005]\naccept = 0.5", "accept"),
                        ("noise = 0.001\nwindow = [0.0005, 0.005]\niterations = 50", "iterations"),
                        ("noise = 0.001\nwindow = [0.0005, 0.005]\nevry = 4", "evry"),
                        ("window = [0.0005, 0.005]", "noise")):  # fmt: skip
        with pytest.raises(CaseError, match=r"\[identifier\]") as err:
            parse(f"{head}[identifier]\n{table}\n", "x.toml", directory=CASE.parent)
        assert rule in str(err.value) and "\n" not in str(err.value)
    late = parse(f"{head}[identifier]\nnoise = 0.001\nwindow = [0.0001, 0.0004]\nevery = 40\n",
                 "x.toml", directory=CASE.parent)  # fmt: skip
    with pytest.raises(CaseError, match=r"\[identifier\]\.window: no sample in it is due"):
        late.build()  # samples 4 to 16, fits at multiples of 40 from the 24th sample on
    continuous = head.replace('mode = "sampled"', 'mode = "continuous"').replace(
        "multirate = 2\n", "")
    with pytest.raises(CaseError, match=r"\[identifier\]: fits the samples"):
        parse(f"{continuous}[identifier]\nnoise = 0.001\nwindow = [0.0005, 0.005]\n", "x.toml",
              directory=CASE.parent)


@pytest.fixture(scope="module")
def model():
    return load(CASE).build()


def test_the_12th_order_truth_keeps_the_gradients_run(model, requires_cc):
    """The order-4 fit of the 12th-order plant fails the box test at every sample (its lag
    changes sign), so the run is the one without [identifier], to the bit (both in the C
    harness, this one calling the identifier)."""
    import dataclasses

    with_fit = runs.run(model)
    without = runs.run(dataclasses.replace(model, case=dataclasses.replace(model.case,
                                                                           identifier=None)))
    assert with_fit.fits == 0 and without.fits == 0
    np.testing.assert_array_equal(with_fit.y, without.y)
    assert with_fit.engine == without.engine == "c"


def test_a_plant_of_the_design_structure_is_identified_in_the_loop(model, requires_cc):
    """Reduced-family member 13 (a plant of the design model's order with its own fast zero;
    the gradient alone leaves it at 4.4 um, the family's worst of its first 20): the fits are
    used and the first seek's error falls below half the gradient's; with 10 nm of
    measurement noise too (the fit then assumes 10 nm)."""
    import dataclasses

    from darcgen.study import vcm

    plant = vcm._in_case_units(model, vcm.Study.default().plant("reduced", 13, vcm.DEFAULT_SEED))
    gradient = dataclasses.replace(model, case=dataclasses.replace(model.case, identifier=None))
    for noise in (0.0, 0.01):
        fitted = model.with_simulation(noise=noise)
        if noise:
            spec = dataclasses.replace(model.case.identifier, noise=noise)
            fitted = dataclasses.replace(fitted, case=dataclasses.replace(fitted.case,
                                                                          identifier=spec))
        res = runs.run(fitted, plant)
        alone = runs.run(gradient.with_simulation(noise=noise), plant)
        assert res.fits >= 4 and alone.fits == 0
        e_fit, e_alone = (runs.metrics(model, r)["e_M"] for r in (res, alone))
        assert e_fit < 0.5 * e_alone, (noise, e_fit, e_alone)


def test_the_harness_and_the_python_loop_run_the_same_identifier(model, requires_cc):
    """The C harness (C identifier, compensated step) and the Python loop (the fit through
    ctypes, the plain step: the same in double to rounding) on a reduced member: the same fits
    used, and the same run to 1e-6 of the move (measured 1.1e-7: a Gauss-Newton step short of
    convergence moves phi by 1e-5 sd with another rounding, test_c_equals_numpy)."""
    from darcgen.simulation import simulate
    from darcgen.study import vcm

    plant = vcm._in_case_units(model, vcm.Study.default().plant("reduced", 13, vcm.DEFAULT_SEED))
    sim = model.simulation()
    kwargs = dict(mode="sampled", step_method=sim.step_method, multirate=sim.multirate,
                  reference=model.reference().signal(model.shape.nyr), x0=model.x0(),
                  output_disturbance=model.output_disturbance(), delay=model.delay,
                  identifier=runs.identifier_run(model))
    ctl = runs.controller(model)
    fast = simulate(plant, ctl, model.P, sim.horizon, sim.ts, engine="c", **kwargs)
    slow = simulate(plant, ctl, model.P, sim.horizon, sim.ts, engine="python", **kwargs)
    assert fast.fits == slow.fits >= 4
    height = model.reference().height
    assert np.abs(fast.y - slow.y).max() < 1e-6 * height


def test_design_writes_the_identifier_and_its_constants(model, tmp_path, requires_cc):
    """``darcgen design`` on a case with [identifier] writes the fit's C, NumPy and a params
    header whose constants are the case's to the bit (a C program reads them back)."""
    from darcgen.cli import main

    out = tmp_path / "out"
    assert main(["design", str(CASE), "--out", str(out)]) == 0
    name = model.case.name
    for suffix in ("_identify.h", "_identify.c", "_identify.py", "_identify_params.h"):
        assert (out / f"{name}{suffix}").is_file(), suffix
    settings = model.identifier()
    main_c = tmp_path / "read.c"
    main_c.write_text("\n".join([
        "#include <stdio.h>", f'#include "{name}_identify_params.h"', "int main(void) {",
        f"    const double *v = (const double *)(const void *)&{name.upper()}_IDENTIFIER; int i;",
        f"    for (i = 0; i < {name.upper()}_ID_NI; ++i) printf(\"%.17g\\n\", v[i]);",
        f'    printf("%d %d %d\\n", {name.upper()}_ID_FIRST, {name.upper()}_ID_LAST, '
        f"{name.upper()}_ID_RATE);",
        "    return 0;", "}", ""]))
    exe = tmp_path / "read"
    subprocess.run([requires_cc, *STRICT_FLAGS, "-I", str(out), "-o", str(exe), str(main_c)],
                   check=True, capture_output=True)  # fmt: skip
    lines = subprocess.run([str(exe)], check=True, capture_output=True,
                           text=True).stdout.split("\n")  # fmt: skip
    np.testing.assert_array_equal(np.array(lines[:-2], dtype=float), settings.constants)
    assert lines[-2].split() == [str(settings.first), str(settings.last), str(settings.rate)]
    record = json.loads((out / f"{name}_params.json").read_text())
    assert record["identifier"]["every"] == settings.every


def test_simulate_and_montecarlo_say_what_the_identifier_did(tmp_path, capsys, requires_cc):
    """The CLI reports the fits used: per run (``identifier_fits``) and per Monte Carlo (plants
    with a fit used); on the case's own family, the 12th-order truth perturbed, none is."""
    from darcgen.cli import main

    assert main(["simulate", str(CASE), "--out", str(tmp_path / "s")]) == 0
    assert "identifier: 0 fits used" in capsys.readouterr().out
    record = json.loads((tmp_path / "s" / "vcm_identified_simulation.json").read_text())
    assert record["identifier_fits"] == 0
    assert main(["montecarlo", str(CASE), "--samples", "2", "--jobs", "1",
                 "--out", str(tmp_path / "m")]) == 0  # fmt: skip
    assert "identifier: a fit used on 0/2 plants" in capsys.readouterr().out
    record = json.loads((tmp_path / "m" / "vcm_identified_montecarlo.json").read_text())
    assert record["summary"]["identified"] == 0
    assert [r["identifier_fits"] for r in record["runs"]] == [0, 0]

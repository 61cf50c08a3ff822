"""[simulation].noise: white measurement noise, one value per sample (method.md section 13.4).

It is held over the sample (the controller reads y once per sample), reproducible from the
case's seed, of the RMS it says in file output units, zero by default (the runs without it are
the runs of before, bit for bit), and refused where there is no sample."""

from __future__ import annotations

import numpy as np
import pytest
from test_case import case_text, error_of

from darcgen.analysis.disturbances import MeasurementNoise
from darcgen.cases import parse, runs
from darcgen.exceptions import ParameterError

SAMPLED = {"dt = 0.01": "dt = 0.01\nts = 0.05"}


def test_the_noise_is_held_over_the_sample_and_has_its_rms() -> None:
    noise = MeasurementNoise(0.3, 0.05, 500.0, seed=4)
    k = np.arange(10_000)
    at, inside = noise(k * 0.05), noise(k * 0.05 + 0.025)
    np.testing.assert_array_equal(at, inside)
    assert np.all(at[1:] != at[:-1])
    assert np.sqrt(np.mean(at**2)) == pytest.approx(0.3, rel=0.03)
    assert abs(np.mean(at)) < 0.3 * 4 / np.sqrt(k.size)
    np.testing.assert_array_equal(MeasurementNoise(0.3, 0.05, 500.0, seed=4)(k * 0.05), at)
    assert not np.array_equal(MeasurementNoise(0.3, 0.05, 500.0, seed=5)(k * 0.05), at)


def test_the_case_key_is_in_file_units_and_reaches_the_measured_output() -> None:
    """noise = 2 nm in a case written in um: 0.002 internally; the run's first measured y
    differs from the noiseless run's by the first noise value (the loop has not acted yet),
    and later samples differ too."""
    plain = parse(case_text(SAMPLED), "t.toml").build()
    noisy = parse(case_text({**SAMPLED, "[simulation]": "[simulation]\nnoise = 0.002"}),
                  "t.toml").build()  # fmt: skip
    assert plain.simulation().noise == 0.0 and plain.output_disturbance() is None
    sim = noisy.simulation()
    assert sim.noise == pytest.approx(0.002 * noisy.units.output_factor, rel=1e-15)
    first = MeasurementNoise(sim.noise, sim.ts, sim.horizon, sim.seed)(0.0)
    a, b = runs.run(plain), runs.run(noisy)
    assert b.y[0] - a.y[0] == pytest.approx(float(first), rel=1e-9)
    assert np.count_nonzero(b.y[1:] != a.y[1:]) > 0.9 * (b.y.size - 1)


def test_zero_noise_is_the_run_of_before() -> None:
    zero = parse(case_text({**SAMPLED, "[simulation]": "[simulation]\nnoise = 0"}),
                 "t.toml").build()  # fmt: skip
    plain = parse(case_text(SAMPLED), "t.toml").build()
    np.testing.assert_array_equal(runs.run(zero).y, runs.run(plain).y)


def test_noise_needs_a_sample_and_a_nonnegative_rms() -> None:
    assert ("[simulation].noise: needs mode = 'sampled'" in
            error_of(case_text({"[simulation]": "[simulation]\nnoise = 0.1"})))  # fmt: skip
    assert "[simulation].noise" in error_of(
        case_text({**SAMPLED, "[simulation]": "[simulation]\nnoise = -1.0"}))


@pytest.mark.parametrize(("rms", "ts"), [(-0.1, 0.05), (float("nan"), 0.05), (0.1, 0.0)])
def test_a_bad_noise_level_is_refused_through_the_api_too(rms: float, ts: float) -> None:
    with pytest.raises(ParameterError, match="measurement noise"):
        MeasurementNoise(rms, ts, 1.0, seed=0)

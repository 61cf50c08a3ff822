"""The stability verdict (darcgen.simulation.verdict, method.md §19): a run that grows is not
stable even when it ends below max_abs, and every run says which criterion judged it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from darcgen.cases import load
from darcgen.cases.runs import metrics, run
from darcgen.cli import main
from darcgen.simulation.verdict import CRITERION, GROWTH, envelope_verdict

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = [ROOT / "darcgen/cases/vcm.toml", ROOT / "darcgen/cases/vcm_firmware.toml",
           ROOT / "darcgen/cases/vcm_sampled.toml", ROOT / "examples/cases/stage.toml"]  # fmt: skip

#: The defect found on main: 1000/((s+10)(s^2+20s+400)) sampled at 1e-5 s with f = 300 and
#: observer poles -50; its nonlinear damping d drives |u| up by ~6.3/s, yet it "completed".
DEFECT = """
[case]
name = "defect"

[units]
time = "s"
output = "rad"
input = "V"

[plant]
poles = [-10.0, [-10.0, 17.320508075688775]]
gain = 1000.0

[design]
k = 0

[box]
relative = 0.2

[gains]
observer_poles = [-50.0, -50.0, -50.0]
gamma = [0.0, 0.0, 0.0, 0.0]
w_scale = 0.0
delta = 0.0
f = [300.0, 300.0, 300.0]
g = [0.0, 0.0, 0.0]
kappa = [0.0, 0.0, 0.0]
d = [D, D, D]
r = [1.0, 1.0, 1.0]

[reference]
kind = "septic"
height = 1.0
time = 0.05

[simulation]
horizon = 0.5
dt = 1e-5
ts = 1e-5
"""

T = np.linspace(0.0, 10.0, 20001)


def judge(e: np.ndarray, u: np.ndarray | None = None) -> tuple[str, float]:
    v = envelope_verdict(T, {"e": e, "u": np.zeros_like(T) if u is None else u})
    assert v.criterion == CRITERION
    return v.verdict, v.growth_rate


def test_decaying_run_is_stable_with_its_negative_rate() -> None:
    verdict, rate = judge(np.exp(-0.5 * T) * np.cos(7.0 * T))
    assert verdict == "stable"
    assert rate == pytest.approx(-0.5, rel=0.05)


def test_bounded_oscillation_and_a_disturbance_switching_on_are_stable() -> None:
    assert judge(np.sin(40.0 * T) + 0.3 * np.sin(3.0 * T))[0] == "stable"
    assert judge(np.where(T > 6.0, np.sin(50.0 * T), 1e-3 * np.exp(-T)))[0] == "stable"


def test_slow_growth_is_caught_and_its_rate_measured() -> None:
    """exp(0.3 t) grows 4.5x over the last half, far below any max_abs."""
    verdict, rate = judge(np.zeros_like(T), 1e-3 * np.exp(0.3 * T) * np.sin(30.0 * T))
    assert verdict == "growing"
    assert rate == pytest.approx(0.3, rel=0.05)


def test_growth_below_the_threshold_or_in_rounding_noise_is_not_growing() -> None:
    rate = 0.9 * 2.0 * math.log(GROWTH) / T[-1]  # a factor 0.9 * ln(GROWTH) over the last half
    assert judge(np.exp(rate * T))[0] == "stable"
    assert judge(np.exp(-5.0 * T) + 1e-15 * np.exp(0.5 * T))[0] == "stable"


def test_too_short_a_run_is_not_judged() -> None:
    v = envelope_verdict(T[:10], {"e": np.exp(T[:10])})
    assert v.verdict == "stable" and v.criterion.startswith("not judged")
    assert math.isnan(v.growth_rate)


def case(tmp_path: Path, d: str) -> Path:
    path = tmp_path / "defect.toml"
    path.write_text(DEFECT.replace("D, D, D", f"{d}, {d}, {d}"))
    return path


def test_defect_is_growing_before_max_abs_and_simulate_exits_1(tmp_path: Path, capsys) -> None:
    path = case(tmp_path, "0.2")
    model = load(path).build()
    res = run(model)
    assert res.verdict == "growing" and not res.stable and res.diverged_at is None
    assert res.criterion == CRITERION and res.message.startswith("growing: |u| envelope")
    assert 1e3 < np.abs(res.u).max() < 1e12  # completed, far below max_abs
    assert res.growth_rate == pytest.approx(6.3, rel=0.05)
    assert all(v is None for v in metrics(model, res).values())

    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 1
    record = json.loads((out / "defect_simulation.json").read_text())
    assert record["verdict"] == "growing" and record["criterion"] == CRITERION
    assert not record["stable"] and record["growth_rate"] == pytest.approx(res.growth_rate)
    assert f"verdict: growing (criterion: {CRITERION})" in capsys.readouterr().out


def test_the_same_loop_without_the_damping_is_stable_and_with_more_it_diverges(
        tmp_path: Path) -> None:  # fmt: skip
    calm = run(load(case(tmp_path, "0.0")).build())
    assert calm.verdict == "stable" and calm.stable
    assert abs(calm.growth_rate) < 0.01  # |u| settles at the input that holds y = y_r
    wild = run(load(case(tmp_path, "1.0")).build())
    assert wild.verdict == "diverged" and not wild.stable and wild.diverged_at is not None
    assert "max_abs" in wild.criterion and math.isnan(wild.growth_rate)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_cases_are_stable(path: Path) -> None:
    res = run(load(path).build())
    assert res.verdict == "stable" and res.stable and res.criterion == CRITERION
    assert res.message == "completed"


def test_montecarlo_rows_and_summary_carry_the_verdict(tmp_path: Path, capsys) -> None:
    path = case(tmp_path, "0.2")
    out = tmp_path / "mc"
    status = main(["montecarlo", str(path), "--samples", "2", "--jobs", "1", "--out", str(out)])
    printed = capsys.readouterr().out
    record = json.loads((out / "defect_montecarlo.json").read_text())
    lost = 2 - record["summary"]["stable"]
    assert lost == 1 and status == 1  # one member grows: exit 1, as simulate exits
    assert "  1 of 2 runs not stable: exit status 1" in printed
    rows = record["runs"]
    assert all(r["criterion"] == CRITERION for r in rows)
    counts = record["summary"]["verdicts"]
    assert sum(counts.values()) == 2 and record["summary"]["stable"] == counts.get("stable", 0)
    assert f"({', '.join(f'{n} {v}' for v, n in counts.items())})" in printed

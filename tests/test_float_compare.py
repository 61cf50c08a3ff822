"""Float vs double (darcgen.cases.runs.compare): a percentage only where the double value is
significant against the metric's own scale, the absolute difference in file units elsewhere,
so a metric at rounding level cannot print +4000 % and a real float difference still shows."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from test_case import BASE, case_text
from test_case_cli import write

from darcgen.cases import load, parse
from darcgen.cases.runs import (
    METRICS,
    RESOLUTION,
    below_resolution,
    compare,
    metric_scales,
    metrics,
    run,
)
from darcgen.cli import main
from darcgen.cli.common import format_differences
from darcgen.pipeline import build_controller

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "cases"

#: BASE's model: a move of 1 um over a 5 s horizon.
MODEL = parse(BASE, "t.toml").build()
#: A double run's metrics (file units: um, V, s): e_F and overshoot at rounding level.
DOUBLE = {"e_M": 0.02, "L2_e": 0.005, "L2_u": 0.8, "e_F": 1e-12, "u_max": 2.0,
          "runout_attenuation": None, "settling_time": 1.5, "overshoot": 0.0}  # fmt: skip


def test_scales_are_the_move_u_max_the_horizon_and_one() -> None:
    scales = metric_scales(MODEL, DOUBLE)
    assert scales == {"e_M": 1.0, "L2_e": 1.0, "L2_u": 2.0, "e_F": 1.0, "u_max": 2.0,
                      "runout_attenuation": 1.0, "settling_time": 5.0, "overshoot": 1.0}
    assert set(scales) == set(METRICS)


def test_a_noise_level_metric_has_no_percentage_but_its_absolute_difference() -> None:
    single = {**DOUBLE, "e_F": 4.1e-11, "overshoot": 3e-9, "e_M": 0.0201}
    got = compare(MODEL, DOUBLE, single)
    assert got["relative_difference"]["e_F"] is None  # was 40: +4000 %
    assert got["relative_difference"]["overshoot"] is None
    assert got["absolute_difference"]["e_F"] == pytest.approx(4.0e-11)
    assert got["absolute_difference"]["overshoot"] == pytest.approx(3e-9)
    assert got["relative_difference"]["e_M"] == pytest.approx(0.005)
    assert got["metrics"] == single
    assert got["resolution"]["e_F"] == RESOLUTION and got["resolution"]["L2_u"] == 2 * RESOLUTION
    line = format_differences(MODEL, got["relative_difference"], below_resolution(got), True)
    assert "e_M +0.500 %" in line and "e_F +4e-11 um" in line
    assert "overshoot +3e-09 (a difference in file units" in line
    assert max(float(p) for p in re.findall(r"([-+]?[\d.]+) %", line)) < 1.0
    assert "e_M +0.500 % /" not in line  # a significant metric: its percentage alone


def test_a_real_float_difference_still_shows() -> None:
    """A float run that is really worse: the percentage of a significant metric, and the
    absolute difference of one whose double value was at rounding level."""
    single = {**DOUBLE, "e_F": 0.3, "u_max": 3.0, "L2_u": 0.8004}
    got = compare(MODEL, DOUBLE, single)
    assert got["relative_difference"]["u_max"] == pytest.approx(0.5)
    assert got["relative_difference"]["L2_u"] == pytest.approx(5e-4)
    assert got["absolute_difference"]["e_F"] == pytest.approx(0.3)
    assert got["absolute_difference"]["e_F"] > 1e3 * got["resolution"]["e_F"]
    line = format_differences(MODEL, got["relative_difference"], below_resolution(got), True)
    assert "u_max +50.000 %" in line and "e_F +0.3 um" in line


def test_the_resolution_is_the_boundary() -> None:
    at, below = RESOLUTION * 1.0, RESOLUTION * 0.999
    for double_e_f, has_relative in ((at, True), (below, False), (0.0, False)):
        got = compare(MODEL, {**DOUBLE, "e_F": double_e_f}, {**DOUBLE, "e_F": 2 * RESOLUTION})
        assert (got["relative_difference"]["e_F"] is not None) is has_relative, double_e_f
    unstable = compare(MODEL, DOUBLE, dict.fromkeys(METRICS))  # a float run that diverged
    assert all(v is None for v in unstable["absolute_difference"].values())
    assert all(v is None for v in unstable["relative_difference"].values())


def test_simulate_float_reports_final_error_in_file_units(requires_cc: str, tmp_path: Path,
                                                           capsys) -> None:  # fmt: skip
    """third_order.toml: the double run's e_F and overshoot are at rounding level (<= 1e-11 of
    the 1 mm move), the float run's at 3e-5; its u_max is really 57 % higher. The JSON keeps
    relative_difference (None there) and adds absolute_difference and resolution."""
    case = EXAMPLES / "third_order.toml"
    out = tmp_path / "sim"
    assert main(["simulate", str(case), "--float", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    record = json.loads((out / "third_order_simulation.json").read_text())
    model = load(case).build()
    double = metrics(model, run(model))
    single = metrics(model, run(model, ctl=build_controller(model.shape, model.case.name,
                                                            float_build=True)))  # fmt: skip
    assert record["metrics"] == double and record["float"]["metrics"] == single
    rel, ab = record["float"]["relative_difference"], record["float"]["absolute_difference"]
    for key in ("e_F", "overshoot"):
        assert abs(double[key]) < RESOLUTION and rel[key] is None
        assert ab[key] == pytest.approx(single[key] - double[key])
    assert rel["u_max"] == pytest.approx(single["u_max"] / double["u_max"] - 1)
    assert rel["u_max"] > 0.1
    line = next(t for t in printed.splitlines() if "float vs double" in t)
    assert f"u_max +{100 * rel['u_max']:.3f} %" in line and re.search(r"e_F \+3\.\d+e-05 mm", line)
    assert max(abs(float(p)) for p in re.findall(r"([-+]?[\d.]+) %", line)) < 100


def test_montecarlo_float_summary_has_both_worsts(requires_cc: str, tmp_path: Path,
                                                  capsys) -> None:  # fmt: skip
    case = write(tmp_path, case_text(append=""), "t.toml")
    out = tmp_path / "mc"
    assert main(["montecarlo", case, "--samples", "3", "--jobs", "1", "--float",
                 "--out", str(out)]) == 0  # fmt: skip
    record = json.loads((out / "t_montecarlo.json").read_text())
    rows, worst = record["runs"], record["summary"]["float"]
    for key in METRICS:
        rel = [r["float"]["relative_difference"][key] for r in rows if r["stable"]]
        below = [below_resolution(r["float"])[key] for r in rows if r["stable"]]
        assert worst["worst_relative_difference"][key] == max(
            (abs(d) for d in rel if d is not None), default=None)
        assert worst["worst_absolute_difference"][key] == max(
            (abs(d) for d in below if d is not None), default=None)
    assert "float vs double, worst over the runs both builds finished: e_M " in \
        capsys.readouterr().out

"""A design model whose numerator and denominator share a root (darcgen.plant.coprime): refused
with one error line, however it is written; a pair 10 % apart, and a truth plant with a
cancellation that is only simulated, are accepted."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_case import case_text

from darcgen.cases import parse
from darcgen.cli import main
from darcgen.plant import COMMON_ROOT_RTOL, nearest_common_root

#: BASE's second-order plant replaced by a third-order one (n = 3, rho = 2), gains to fit.
THIRD = {"poles = [[-1.0, 2.0]]\ngain = 5.0\n": "{plant}",
         "observer_poles = [-4.0, -5.0]": "observer_poles = [-4.0, -5.0, -6.0]",
         "gamma = [0.01, 0.01, 0.01]": "gamma = [0.01, 0.01, 0.01, 0.01, 0.01]"}  # fmt: skip
DEN = "den = [1.0, 6.0, 11.0, 6.0]\n"  # (s + 1)(s + 2)(s + 3)
CANCELLED = [f"num = [1.0, 2.0]\n{DEN}",  # (s + 2) / ((s + 1)(s + 2)(s + 3))
             "zeros = [-2.0]\npoles = [-1.0, -2.0, -3.0]\ngain = 1.0\n",
             "num = [1.0, 1.0]\nden = [1.0, 3.0, 3.0, 1.0]\n"]  # (s + 1) / (s + 1)^3 # fmt: skip
APART = [f"num = [1.0, 2.2]\n{DEN}", "zeros = [-2.2]\npoles = [-1.0, -2.0, -3.0]\ngain = 1.0\n"]


def third(plant: str, append: str = "") -> str:
    return case_text({k: v.format(plant=plant) for k, v in THIRD.items()}, append)


def _sylvester(den: np.ndarray, num: np.ndarray) -> np.ndarray:
    """The Sylvester matrix of A(s) and B(s): the map from the K-filters' filtered signals to
    the regressor, singular exactly when A and B share a root."""
    n, m = den.size - 1, num.size - 1
    s = np.zeros((n + m, n + m))
    for i in range(m):
        s[i, i:i + n + 1] = den
    for i in range(n):
        s[m + i, i:i + m + 1] = num
    return s


@pytest.mark.parametrize("plant", CANCELLED)
def test_a_shared_root_is_one_error_and_nothing_written(tmp_path: Path, capsys,
                                                        plant: str) -> None:  # fmt: skip
    case, out = tmp_path / "t.toml", tmp_path / "out"
    case.write_text(third(plant))
    assert main(["design", str(case), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and captured.out == "" and not out.exists()
    root = "-1" if "3.0, 3.0" in plant else "-2"
    assert lines[0].startswith(f"error: t.toml: [plant]: numerator and denominator share the "
                               f"root {root} rad/s (within a relative 1e-06 of their "
                               "coefficients)")  # fmt: skip
    assert lines[0].endswith("cancel the root, or give a [design_model] without it, "
                             "or a [reduction]")  # fmt: skip


@pytest.mark.parametrize("plant", APART)
def test_a_pair_ten_percent_apart_is_designed_at_full_order(plant: str) -> None:
    model = parse(third(plant), "t.toml").build()
    assert model.shape.n == 3 and model.truth.nstates == 3


def test_a_design_model_with_a_shared_root_is_refused() -> None:
    text = case_text(append=f"\n[design_model]\nnum = [1.0, 2.0]\n{DEN}")
    with pytest.raises(Exception, match=r"t.toml: \[design_model\]: numerator and denominator "
                                        r"share the root -2 .* or give a \[reduction\]$"):
        parse(text, "t.toml").build()


def test_a_truth_plant_with_a_cancellation_is_simulated(tmp_path: Path) -> None:
    """[plant] with (s + 2) cancelled, designed on [design_model] (its minimal form): the truth
    is realized at the cancelled order and the run is the minimal plant's."""
    design = "poles = [-1.0, -3.0]\ngain = 1.0\n"
    cancelled = case_text({"poles = [[-1.0, 2.0]]\ngain = 5.0\n": f"num = [1.0, 2.0]\n{DEN}"},
                          f"\n[design_model]\n{design}")  # fmt: skip
    minimal = case_text({"poles = [[-1.0, 2.0]]\ngain = 5.0\n": design},
                        f"\n[design_model]\n{design}")  # fmt: skip
    assert parse(cancelled, "t.toml").build().truth.nstates == 2
    records = []
    for name, text in (("c", cancelled), ("m", minimal)):
        case, out = tmp_path / f"{name}.toml", tmp_path / name
        case.write_text(text)
        assert main(["simulate", str(case), "--out", str(out)]) == 0
        records.append(json.loads((out / f"{name}_simulation.json").read_text()))
    assert records[0]["stable"] and records[0]["metrics"]["e_M"] > 0
    for key, value in records[0]["metrics"].items():
        other = records[1]["metrics"][key]
        assert (value is None) == (other is None), key
        assert value is None or value == pytest.approx(other, rel=1e-6, abs=1e-12), key


def test_the_tolerance_sits_where_the_identification_is_ill_posed() -> None:
    """The error (least relative change of coefficients that makes the pair common) against the
    Sylvester matrix's condition: refused pairs make it > 1e7, a pair 10 % apart ~4e3."""
    den = np.poly([-1.0, -2.0, -3.0])
    for eps, refused in ((0.0, True), (1e-9, True), (1e-6, True), (1e-2, False), (0.1, False)):
        num = np.poly([-2.0 * (1.0 + eps)])
        common = nearest_common_root(num, den)
        assert common is not None and common.shared == refused, eps
        cond = np.linalg.cond(_sylvester(den, num))
        assert (cond > 1e7) if refused else (cond < 1e5), (eps, cond)


def test_the_test_is_local_to_the_root() -> None:
    """Independent of the time unit (s -> c s) and of a multiple root's scatter; a numerator
    without roots shares none."""
    den = np.poly([-1.0, -1.0, -1.0, -50.0])
    for c in (1e-3, 1.0, 1e3):
        scaled = [np.poly(np.array(r) * c) for r in ([-1.0 - 1e-3], [-1.0, -1.0, -1.0, -50.0])]
        common = nearest_common_root(*scaled)
        assert common is not None and common.shared
        assert common.root == pytest.approx(-c * (1.0 + 1e-3), rel=1e-9)
    assert nearest_common_root(np.poly([-1.0, -1.0]), den).error <= 1e-15
    apart = nearest_common_root(np.poly([-1.5]), den)
    assert apart is not None and apart.error > 1e3 * COMMON_ROOT_RTOL
    assert nearest_common_root([2.0], den) is None


def test_a_reduction_of_a_plant_with_a_near_pair_is_designed() -> None:
    """The pair 1e-7 apart is kept by the realization (order 3) and dropped by the reduction:
    the design model is the minimal one, not refused."""
    near = "zeros = [-2.0000002]\npoles = [-1.0, -2.0, -3.0]\ngain = 1.0\n"
    with pytest.raises(Exception, match="share the root -2 "):
        parse(third(near), "t.toml").build()
    reduced = case_text({"poles = [[-1.0, 2.0]]\ngain = 5.0\n": near, "k = 0": "k = 1",
                         "gamma = [0.01, 0.01, 0.01]": "gamma = [0.01, 0.01, 0.01, 0.01]"},
                        "\n[reduction]\norder = 2\n")  # fmt: skip
    model = parse(reduced, "t.toml").build()
    assert model.truth.nstates == 3 and model.shape.n == 2
    assert model.reduction_bound is not None and model.reduction_bound < 1e-6

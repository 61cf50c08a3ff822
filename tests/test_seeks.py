"""Seeks with the estimates kept (docs/method.md section 22.9):
``darcgen.cases.runs.repeated_seeks``, ``darcgen montecarlo --seeks`` and the VCM study's later
seeks in ``monte_carlo_sampled``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from darcgen.cases import load
from darcgen.cases.runs import montecarlo, repeated_seeks, run
from darcgen.cli import main
from darcgen.exceptions import ParameterError
from darcgen.pipeline import build_controller
from darcgen.study import vcm

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "cases"
MAGLEV = EXAMPLES / "maglev.toml"  # box family, every estimate adapted
DC_MOTOR = EXAMPLES / "dc_motor.toml"  # Gamma = 0: nothing to keep


@pytest.fixture(scope="module")
def maglev():
    model = load(MAGLEV).build()
    return model, build_controller(model.shape, model.case.name)


def test_a_later_seek_is_a_run_from_the_estimates_the_one_before_ended_with(maglev) -> None:
    model, ctl = maglev
    plant = model.plant_sample(3)
    done = repeated_seeks(model, plant, ctl, 3)
    assert len(done) == 3 and all(r.stable for r in done)
    np.testing.assert_array_equal(done[0].e, run(model, plant, ctl).e)  # the first is the run
    th = model.shape.state_slices["theta_hat"]
    for before, after in zip(done, done[1:], strict=False):
        np.testing.assert_array_equal(after.theta_hat[:, 0], before.theta_hat[:, -1])
        again = run(model, plant, ctl, theta_start=before.theta_hat[:, -1])
        np.testing.assert_array_equal(after.e, again.e)
        assert not np.array_equal(after.e, before.e)  # the estimates moved, so did the run
    np.testing.assert_array_equal(done[0].theta_hat[:, 0], model.x0()[th])  # x0 untouched
    assert repeated_seeks(model, plant, ctl, 1, first=done[0]) == [done[0]]
    with pytest.raises(ParameterError, match="seeks must be >= 1, got 0"):
        repeated_seeks(model, plant, ctl, 0)


def test_without_adaptation_every_seek_repeats_the_first() -> None:
    model = load(DC_MOTOR).build()
    assert not np.any(model.P[model.shape.param_slices["gamma"]])
    first, second = repeated_seeks(model, model.plant_sample(0),
                                   build_controller(model.shape, model.case.name), 2)  # fmt: skip
    np.testing.assert_array_equal(first.e, second.e)


def test_montecarlo_seeks_report_each_later_seek_and_adaptation_pays(maglev) -> None:
    """On maglev's parametric family (not a case tuned for this) the kept estimates lower the
    family's median and worst e_M from the first seek to the third."""
    model, _ = maglev
    rows, summary, _ = montecarlo(model, 8, 1, seeks=3)
    assert [s["seek"] for s in summary["seeks"]] == [2, 3]
    assert all(len(r["seeks"]) == 2 for r in rows)
    third = [r["seeks"][1]["e_M"] for r in rows]
    assert summary["seeks"][1]["worst"]["e_M"] == max(third)
    assert summary["seeks"][1]["stable"] == 8
    first = [r["e_M"] for r in rows]
    assert np.median(third) < np.median(first) and max(third) < max(first)
    plain_rows, plain, _ = montecarlo(model, 1, 1)
    assert "seeks" not in plain and "seeks" not in plain_rows[0]
    with pytest.raises(ParameterError, match="seeks must be >= 1"):
        montecarlo(model, 1, 1, seeks=0)


def test_montecarlo_cli_seeks(tmp_path, capsys) -> None:
    assert main(["montecarlo", str(MAGLEV), "--samples", "2", "--jobs", "1", "--seeks", "2",
                 "--out", str(tmp_path / "o")]) == 0  # fmt: skip
    assert "  seek 2, estimates kept from seek 1: 2/2 runs stable; worst: e_M = " in (
        capsys.readouterr().out)
    assert main(["montecarlo", str(MAGLEV), "--seeks", "0", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: argument --seeks: must be an integer in 1..100, got 0"]
    assert not (tmp_path / "x").exists()


def test_the_study_counts_a_member_lost_before_a_seek_as_unstable_there() -> None:
    rows = [{"family": "reduced", "index": 0, "stable": True,
             "seeks": [{"stable": True, "e_M_um": 1.0, "L2_e_um": 0.5, "L2_u_V": 2.0}]},
            {"family": "full", "index": 0, "stable": True,
             "seeks": [{"stable": False}]}]  # fmt: skip
    later = vcm._seek_summaries(rows)
    assert [s["seek"] for s in later] == list(range(2, vcm.SEEKS + 1))
    assert later[0]["unstable"] == 1 and later[0]["worst"]["e_M_um"] == 1.0
    assert later[0]["by_family"]["full"]["unstable"] == 1
    assert all(s["unstable"] == 2 for s in later[1:])  # nobody ran seek 3: both count lost


def test_a_plant_lost_in_a_later_seek_fails_the_command(tmp_path, capsys, monkeypatch) -> None:
    """Exit status 1 when a member is lost in any seek, not only the first, as simulate's."""
    from darcgen.cli import montecarlo as command

    real = command.montecarlo

    def lose_one(*args, **kwargs):
        rows, summary, env = real(*args, **kwargs)
        summary["seeks"][-1]["stable"] -= 1
        return rows, summary, env

    monkeypatch.setattr(command, "montecarlo", lose_one)
    assert main(["montecarlo", str(MAGLEV), "--samples", "2", "--jobs", "1", "--seeks", "3",
                 "--out", str(tmp_path / "o")]) == 1  # fmt: skip
    out = capsys.readouterr().out
    assert "seek 3, estimates kept from seek 2: 1/2 runs stable" in out
    assert "  1 of 2 plants lost a seek: exit status 1" in out

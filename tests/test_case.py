"""Case files (darcgen.cases): one test per validation rule, units, references, the VCM case."""

from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from darcgen.cases import CASES_DIR, load, parse
from darcgen.exceptions import CaseError
from darcgen.study.gains import GAIN_CASES

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "cases"

#: A small valid case: 2nd-order plant (n = 2, rho = 2), k = 0, conventional ARC.
BASE = """\
[units]
time = "s"
output = "um"
input = "V"

[plant]
poles = [[-1.0, 2.0]]
gain = 5.0

[design]
k = 0

[box]
relative = 0.2

[gains]
observer_poles = [-4.0, -5.0]
gamma = [0.01, 0.01, 0.01]
w_scale = 1.0
delta = 0.1
f = [1.0, 2.0]
g = [0.0, 0.0]
kappa = [0.0, 0.0]
d = [0.0, 0.0]
r = [10.0, 10.0]

[reference]
kind = "min_jerk"
height = 1.0
time = 2.0

[simulation]
horizon = 5.0
dt = 0.01
"""


#: BASE with a disturbance basis: a constant and a sine (p = 2, D(s) = 0.5, l = 0).
BASIS_EDITS = {"k = 0": "k = 0\np = 2",
               "gamma = [0.01, 0.01, 0.01]": "gamma = [0.01, 0.01, 0.01, 1.0, 1.0]"}
BASIS_TABLE = """
[basis]
q = ["constant", ["sin", 0.3]]
t_on = 1.0
d = [0.5]
sigma = [0.4, -0.2]
sigma_min = [-1.0, -1.0]
sigma_max = [1.0, 1.0]
"""


def case_text(replace: dict[str, str] | None = None, append: str = "",
              base: str = BASE) -> str:  # fmt: skip
    """``base`` with some lines replaced (old -> new) and text appended."""
    text = base
    for old, new in (replace or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    return text + append


def error_of(text: str) -> str:
    with pytest.raises(CaseError) as info:
        parse(text, "t.toml").build()
    message = str(info.value)
    assert "\n" not in message and message.startswith("t.toml: ")
    return message


def test_base_case_is_valid() -> None:
    model = parse(BASE, "t.toml").build()
    assert model.shape.tag == "n2r2k0"
    assert model.report()["A0 Hurwitz"].certified


RULES = [
    # (what, replacements, appended text, expected message fragment)
    (
        "unknown key, did-you-mean",
        {"kappa = [0.0, 0.0]": "kapa = [0.0, 0.0]"},
        "",
        "[gains].kapa: unknown key (did you mean 'kappa'?)",
    ),
    (
        "unknown table",
        {},
        "[reduce]\norder = 1\n",
        "t.toml: [reduce]: unknown table (did you mean [reduction]?)",
    ),
    (
        "unknown table, far from every name",
        {},
        "[empty]\n",
        "t.toml: [empty]: unknown table (the tables are [case], [units], [plant],",
    ),
    ("missing table", {"[design]\nk = 0\n": ""}, "", "[design]: table is required"),
    ("missing key", {"gain = 5.0\n": ""}, "", "[plant].gain: is required"),
    ("wrong type", {"k = 0": 'k = "zero"'}, "", "[design].k: must be an integer, got string"),
    (
        "boolean is no number",
        {"delta = 0.1": "delta = true"},
        "",
        "[gains].delta: must be a number",
    ),
    ("nan", {"height = 1.0": "height = nan"}, "", "[reference].height: must be finite, got nan"),
    ("inf", {"gain = 5.0": "gain = inf"}, "", "[plant].gain: must be finite"),
    ("negative gain", {"d = [0.0, 0.0]": "d = [0.0, -1.0]"}, "", "[gains].d[1]: must be >= 0"),
    ("f must be positive", {"f = [1.0, 2.0]": "f = [0.0, 2.0]"}, "", "[gains].f[0]: must be > 0"),
    (
        "per-step length",
        {"r = [10.0, 10.0]": "r = [10.0, 10.0, 10.0]"},
        "",
        "[gains].r: must have N = 2 entries, got 3",
    ),
    (
        "theta length",
        {"gamma = [0.01, 0.01, 0.01]": "gamma = [0.01]"},
        "",
        "[gains].gamma: must have n_theta = 3 entries, got 1",
    ),
    (
        "observer poles",
        {"observer_poles = [-4.0, -5.0]": "observer_poles = [-4.0]"},
        "",
        "[gains].observer_poles: must have n = 2 poles",
    ),
    (
        "one of two",
        {"w_scale = 1.0": "w_scale = 1.0\nw = [1.0, 1.0, 1.0]"},
        "",
        "[gains].w: give exactly one of w and w_scale",
    ),
    (
        "improper zpk",
        {"gain = 5.0": "gain = 5.0\nzeros = [[-1.0, 1.0], -3.0]"},
        "",
        "[plant].zeros: improper plant: 3 zeros but only 2 poles",
    ),
    (
        "improper tf",
        {"poles = [[-1.0, 2.0]]\ngain = 5.0": "num = [1.0, 0.0, 1.0]\nden = [1.0, 1.0]"},
        "",
        "[plant].num: improper plant",
    ),
    (
        "two plant forms",
        {"gain = 5.0": "gain = 5.0\nnum = [1.0]"},
        "",
        "[plant]: give exactly one of",
    ),
    (
        "reduction below the unstable poles it keeps",
        {"poles = [[-1.0, 2.0]]": "poles = [[1.0, 2.0], -3.0]"},
        "[reduction]\norder = 1\n",
        "[reduction]: reduce: order 1 is below the 2 poles on or right of the imaginary axis",
    ),
    (
        "reduction order",
        {"poles = [[-1.0, 2.0]]": "poles = [[-1.0, 2.0], -3.0]"},
        "[reduction]\norder = 3\n",
        "[reduction].order: must be in 1..2",
    ),
    (
        "impossible order (ShapeError)",
        {"k = 0": "k = 1"},
        "",
        "[design].k: dynamic order k must be in 0..n - rho = 0, got k = 1",
    ),
    (
        "box without the nominal model",
        {"relative = 0.2": "theta_min = [-1.5, -6.0, 4.0]\ntheta_max = [-1.0, -4.0, 6.0]"},
        "",
        "[box]: the box must contain the nominal model: theta[0] (-a_1) = -2 is outside",
    ),
    (
        "b_m interval with 0",
        {"relative = 0.2": "theta_min = [-3.0, -6.0, -1.0]\ntheta_max = [-1.0, -4.0, 6.0]"},
        "",
        "[box]: the b_m interval [-1, 6] contains 0",
    ),
    (
        "empty box entry",
        {"relative = 0.2": "theta_min = [1.0]\ntheta_max = [0.0]"},
        "",
        "[box].theta_max[0]: must be > theta_min[0]",
    ),
    ("relative box range", {"relative = 0.2": "relative = 1.5"}, "", "[box].relative: must be < 1"),
    (
        "non-minimum-phase design model",
        {"gain = 5.0": "gain = 5.0\nzeros = [2.0]", "k = 0": "k = 0"},
        "",
        "[plant]: the design model is not minimum phase (zero at 2 rad/s)",
    ),
    (
        "non-minimum-phase zero in file units, with the fix",
        {"gain = 5.0": "gain = 5.0\nzeros = [2.0]",
         'input = "V"': 'input = "V"\ninternal_time = "ms"'},
        "",
        "[plant]: the design model is not minimum phase (zero at 2 rad/s); the truth plant may be, "
        "the design model must not: give a minimum-phase [design_model], or a [reduction]",
    ),
    (
        "non-minimum-phase reduction, with fastest_zero as the fix",  # the QA pass's conveyor
        {"poles = [[-1.0, 2.0]]\ngain = 5.0": "poles = [-0.6667, -3.333, -25.0]\ngain = 1.111"},
        "[reduction]\norder = 2\n",
        "[reduction]: the design model is not minimum phase (zero at 29 rad/s); the truth plant "
        "may be, the design model must not: give [reduction].fastest_zero below 29 rad/s (the "
        "zeros above it removed, the DC gain kept), or choose another [reduction].order or method",
    ),
    (
        "a runout above the Nyquist frequency of dt",  # a 2000 Hz runout at 10 ms: 7.6e10
        {"dt = 0.01": "dt = 0.01\n\n[disturbance]\nt_on = 1.0\nsin_terms = [[0.1, 60.0]]"},
        "",
        "[disturbance].sin_terms[0]: 60 cycles/s is at or above the Nyquist frequency "
        "1 / (2 dt) = 50 cycles/s of the continuous run, whose samples see it as 40 cycles/s: "
        "lower it, or make [simulation].dt smaller",
    ),
    (
        "a basis function above the Nyquist frequency of ts",
        {**BASIS_EDITS, "dt = 0.01": "dt = 0.01\nts = 0.1"},
        BASIS_TABLE.replace('["sin", 0.3]', '["sin", 10.0]'),
        "[basis].q[1]: 10 cycles/s is at or above the Nyquist frequency 1 / (2 ts) = 5 "
        "cycles/s of the sampled run, whose samples see it as 0 cycles/s",
    ),
    (
        "a delay in the design model",  # a dead-time plant's user tried it: 'unknown key'
        {"gain = 5.0": "gain = 5.0\n\n[design_model]\npoles = [[-1.0, 2.0]]\ngain = 5.0\n"
                       "delay = 0.1"},
        "",
        "[design_model].delay: unknown key (the design model has no delay: [plant].delay is the "
        "truth's, and [design].sampler_lag = true designs on it as a lag",
    ),
    (
        "a step after the horizon",  # y_r = 0 over the whole run, and no word of it
        {'kind = "min_jerk"\nheight = 1.0\ntime = 2.0':
         'kind = "step"\nheight = 1.0\nat = 6.0\nprefilter_order = 2\nbandwidth = 5.0'},
        "",
        "[reference].at: the step must come before the end of the run ([simulation].horizon = "
        "5 s); got 6 s",
    ),
    (
        "a delay as long as the horizon",  # the run was 'stable' with u never reaching the plant
        {"gain = 5.0": "gain = 5.0\ndelay = 4.0", "dt = 0.01": "dt = 0.01\ncompute_delay = 1.0"},
        "",
        "[simulation].horizon: must be longer than the input's delay ([plant].delay + "
        "[simulation].compute_delay = 5 s), or the truth plant sees no input within the run; "
        "got 5 s",
    ),
    (
        "biproper design model",
        {"gain = 5.0": "gain = 5.0\nzeros = [-2.0, -3.0]"},
        "",
        "[plant]: the plant is biproper",
    ),
    (
        "reference too rough for N",
        {
            "poles = [[-1.0, 2.0]]": "poles = [[-1.0, 2.0], [-2.0, 3.0]]",
            "observer_poles = [-4.0, -5.0]": "observer_poles = [-4.0, -5.0, -6.0, -7.0]",
            "gamma = [0.01, 0.01, 0.01]": "gamma = [0.01, 0.01, 0.01, 0.01, 0.01]",
            "f = [1.0, 2.0]": "f = [1.0, 2.0, 3.0, 4.0]",
            "g = [0.0, 0.0]": "g = [0.0, 0.0, 0.0, 0.0]",
            "kappa = [0.0, 0.0]": "kappa = [0.0, 0.0, 0.0, 0.0]",
            "d = [0.0, 0.0]": "d = [0.0, 0.0, 0.0, 0.0]",
            "r = [10.0, 10.0]": "r = [1.0, 1.0, 1.0, 1.0]",
        },
        "",
        "[reference].kind: min_jerk keeps only y_r .. y_r^(3) bounded; the law needs y_r^(N) "
        "with N = 4",
    ),
    (
        "septic too rough for N = 5: a step, not septic again",
        {
            "poles = [[-1.0, 2.0]]": "poles = [[-1.0, 2.0], [-2.0, 3.0], -4.0]",
            'kind = "min_jerk"': 'kind = "septic"',
            "observer_poles = [-4.0, -5.0]": "observer_poles = [-4.0, -5.0, -6.0, -7.0, -8.0]",
            "gamma = [0.01, 0.01, 0.01]": "gamma = [0.01, 0.01, 0.01, 0.01, 0.01, 0.01]",
            "f = [1.0, 2.0]": "f = [1.0, 2.0, 3.0, 4.0, 5.0]",
            "g = [0.0, 0.0]": "g = [0.0, 0.0, 0.0, 0.0, 0.0]",
            "kappa = [0.0, 0.0]": "kappa = [0.0, 0.0, 0.0, 0.0, 0.0]",
            "d = [0.0, 0.0]": "d = [0.0, 0.0, 0.0, 0.0, 0.0]",
            "r = [10.0, 10.0]": "r = [1.0, 1.0, 1.0, 1.0, 1.0]",
        },
        "",
        "[reference].kind: septic keeps only y_r .. y_r^(4) bounded; the law needs y_r^(N) "
        "with N = 5 (use a step with prefilter_order >= 5)",
    ),
    (
        "prefilter order",
        {
            'kind = "min_jerk"': 'kind = "step"',
            "time = 2.0": "prefilter_order = 1\nbandwidth = 3.0",
        },
        "",
        "[reference].prefilter_order: step keeps only y_r .. y_r^(1) bounded",
    ),
    (
        "choice with did-you-mean",
        {'kind = "min_jerk"': 'kind = "septik"'},
        "",
        "[reference].kind: unknown value 'septik' (did you mean 'septic'?)",
    ),
    (
        "unit family",
        {'input = "V"': 'input = "V"\ninternal_input = "mA"'},
        "",
        "[units].internal_input: 'mA' measures current, but input 'V' measures voltage",
    ),
    ("time unit", {'time = "s"': 'time = "um"'}, "", "[units].time: 'um' is not a time unit"),
    (
        "unknown unit, with the way to define one",
        {'input = "V"': 'input = "Vv"'},
        "",
        "[units].input: unknown unit 'Vv' (did you mean 'V'?); use one of s, ms,",
    ),
    (
        "unknown internal unit",
        {'input = "V"': 'input = "V"\ninternal_input = "kV"'},
        "",
        'or define it in [units.define] as a number times one of them (e.g. track = "0.254 um")',
    ),
    (
        "sampled needs ts",
        {"dt = 0.01": 'dt = 0.01\nmode = "sampled"'},
        "",
        "[simulation].ts: is required with mode = 'sampled'",
    ),
    ("step longer than horizon", {"dt = 0.01": "dt = 7.0"}, "", "[simulation].dt: must be < 5"),
    ("C name", {}, '[case]\nname = "9lives"\n', "[case].name:"),
    ("TOML syntax error with line", {"k = 0": "k = = 0"}, "", "TOML syntax error: "),
    ("a table that is not one line", {}, '["x\\ny"]\n', "t.toml: ['x\\ny']: unknown table"),
    # the disturbance basis
    ("p needs a basis", {"k = 0": "k = 0\np = 1"}, "", "[design].p: p = 1 basis functions need a "
                                                       "[basis] table"),
    ("basis needs p", {}, BASIS_TABLE, "[basis]: only belongs to a design with [design].p > 0"),
    ("basis size", {**BASIS_EDITS, "k = 0\np = 2": "k = 0\np = 3"}, BASIS_TABLE,
     "[basis].q: must be a list of p = 3 basis functions, got 2 entries"),
    ("basis kind", BASIS_EDITS, BASIS_TABLE.replace('["sin", 0.3]', '["tan", 0.3]'),
     '[basis].q[1]: must be "constant", ["cos", cycles] or ["sin", cycles], got a list of 2'),
    ("basis frequency", BASIS_EDITS, BASIS_TABLE.replace('["sin", 0.3]', '["sin", -0.3]'),
     "[basis].q[1]: must be > 0, got -0.3"),
    ("D leading zero", BASIS_EDITS, BASIS_TABLE.replace("d = [0.5]", "d = [0.0, 0.5]"),
     "[basis].d: must list D(s)'s coefficients, highest power first, the first nonzero"),
    ("D degree", BASIS_EDITS, BASIS_TABLE.replace("d = [0.5]", "d = [1.0, 0.5]"),
     "[basis].d: D(s) has degree 1; the design model (n = 2) allows degree <= n - 2 = 0"),
    ("no basis at n = 1", {**BASIS_EDITS, "poles = [[-1.0, 2.0]]": "poles = [-1.0]"},
     BASIS_TABLE, "[design].p: a first-order design model (n = 1) takes no disturbance basis "
     "(D(s) needs degree <= n - 2, method.md section 1); set p = 0 and remove [basis]"),
    ("sigma in its box", BASIS_EDITS, BASIS_TABLE.replace("sigma = [0.4,", "sigma = [1.4,"),
     "[basis].sigma[0]: the box must contain the truth: 1.4 is outside [-1, 1]"),
    ("sigma box order", BASIS_EDITS,
     BASIS_TABLE.replace("sigma_max = [1.0, 1.0]", "sigma_max = [1.0, -1.0]"),
     "[basis].sigma_max[1]: must be > sigma_min[1] = -1, got -1"),
    ("sigma box size", BASIS_EDITS,
     BASIS_TABLE.replace("sigma_min = [-1.0, -1.0]", "sigma_min = [-1.0]"),
     "[basis].sigma_min: must have p = 2 entries, got 1"),
    ("gamma covers sigma", {**BASIS_EDITS, "1.0, 1.0]": "1.0]"}, BASIS_TABLE,
     "[gains].gamma: must have n_theta = 5 entries, got 4"),
    ("plant box without sigma", {**BASIS_EDITS, "relative = 0.2": "theta_min = [-3, -6, 4, 0]\n"
                                 "theta_max = [-1, -4, 6, 1]"}, BASIS_TABLE,
     "[box].theta_min: must have n + m + 1 (the plant's -a and b) = 3 entries, got 4"),
]


@pytest.mark.parametrize(
    ("what", "replace", "append", "expected"), RULES, ids=[r[0] for r in RULES]
)
def test_validation_rule(what: str, replace: dict[str, str], append: str, expected: str) -> None:
    message = error_of(case_text(replace, append))
    assert expected in message


def test_toml_syntax_error_names_the_line() -> None:
    assert re.search(r"\(at line \d+, column \d+\)", error_of(case_text({"k = 0": "k = = 0"})))


def test_relative_box_on_a_zero_coefficient() -> None:
    text = (EXAMPLES / "stage.toml").read_text()
    text = re.sub(r"theta_min = .*\ntheta_max = .*\n", "relative = 0.1\n", text)
    assert "[box].relative: theta[2] (-a_1) of the design model is 0" in error_of(text)


def test_unreadable_and_non_utf8_files(tmp_path: Path) -> None:
    with pytest.raises(CaseError, match=r"missing.toml: cannot read"):
        load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'[units]\ntime = "\xff"\n')
    with pytest.raises(CaseError, match=r"bad.toml: not UTF-8"):
        load(bad)


# -- units ---------------------------------------------------------------------------------------


def test_units_convert_every_time_and_length() -> None:
    model = load(CASES_DIR / "vcm.toml").build()
    assert (model.units.internal_time, model.units.internal_output) == ("ms", "um")
    sim = model.simulation()
    assert sim.horizon == pytest.approx(20.0) and sim.ts == pytest.approx(0.025)
    w = model.disturbance()
    assert w is not None and w.t_on == pytest.approx(10.0)
    assert w.cos_terms[0][1] == pytest.approx(110 * math.pi * 1e-3)  # 55 Hz in rad/ms
    assert model.reference().time == pytest.approx(5.0)


def test_a_process_plant_is_written_in_degc_and_percent() -> None:
    """A temperature loop's output in degC (a difference: the size of K) and a valve's input in
    %: 0.5 degC written as a 500 mK internal output, an input of 2 % as 0.02 of the range."""
    text = case_text({'output = "um"': 'output = "degC"\ninternal_output = "mK"',
                      'input = "V"': 'input = "%"'})
    units = parse(text, "t.toml").build().units
    assert (units.output_factor, units.input_factor) == (pytest.approx(1e3), 1.0)
    assert (units.quantity("degC"), units.quantity("%")) == ("temperature", "ratio")
    with pytest.raises(CaseError, match=r"'mK' measures temperature, but output 'um' measures"):
        parse(case_text({'input = "V"': 'input = "V"\ninternal_output = "mK"'}), "t.toml")


SPEED_LOOP = """\
[units]
time = "s"
output = "rpm"
input = "V"
internal_time = "ms"
internal_output = "rad/s"

[plant]
poles = [-20.0]
gain = 7640.0

[design]
k = 0

[box]
relative = 0.2

[gains]
observer_poles = [-0.1]
gamma = [0.0, 0.0]
w_scale = 0.0
delta = 0.0
f = [0.1]
g = [0.0]
kappa = [0.0]
d = [0.0]
r = [1.0]

[reference]
kind = "step"
height = 1000.0
prefilter_order = 1
bandwidth = 50.0

[simulation]
horizon = 0.5
dt = 1e-4
"""


def test_a_speed_loop_is_written_in_rpm() -> None:
    """A motor's speed loop, y in rpm (a speed: 'rad/s' and 'rpm' were unknown units, 'did you
    mean rad?'), designed in rad/s and ms: b_0 = 7640 rpm/(V s) is 0.8 rad/s per V per ms,
    the speed's unit kept whatever the internal time unit; a family of its own."""
    model = parse(SPEED_LOOP, "t.toml").build()
    assert model.shape.tag == "n1r1k0"
    np.testing.assert_allclose(model.theta, [-0.02, 7640.0 * math.pi / 30.0 / 1e3], rtol=1e-12)
    assert model.units.quantity("rpm") == model.units.quantity("rad/s") == "angular velocity"
    with pytest.raises(CaseError, match=r"'mm/s' measures velocity, but output 'rpm' measures "
                                        r"angular velocity"):  # fmt: skip
        parse(SPEED_LOOP.replace('internal_output = "rad/s"', 'internal_output = "mm/s"'),
              "t.toml")


def test_auto_units_pick_well_scaled_ones() -> None:
    text = (CASES_DIR / "vcm.toml").read_text()
    text = text.replace('internal_time = "ms"', 'internal_time = "auto"')
    text = text.replace('internal_output = "um"', 'internal_output = "auto"')
    model = parse(text, "vcm.toml").build()
    assert (model.units.internal_time, model.units.internal_output) == ("ms", "mm")


def test_fastest_zero_drops_the_reduced_models_fast_zero() -> None:
    """The VCM's Hankel model has a real zero at -34.8 /ms beside its pair at 1.49 /ms:
    [reduction].fastest_zero = 10000 rad/s removes it (rho 1 -> 2) and keeps the DC gain; the
    error bound grows by the removed part's size."""
    import control

    text = (CASES_DIR / "vcm.toml").read_text()
    plain = parse(text, "vcm.toml").build()
    text = text.replace('method = "hankel"\n', 'method = "hankel"\nfastest_zero = 10000.0\n', 1)
    fast = parse(text.replace("k = 1\n", "k = 0\n"), "vcm.toml").build(
        gains=lambda shape, design: {**dict(plain.case.gains), "gamma": [0.0] * shape.ntheta,
                                     **{key: [0.1] * shape.nsteps
                                        for key in ("f", "g", "kappa", "d", "r")}})  # fmt: skip
    assert (plain.shape.rho, fast.shape.rho) == (1, 2) and fast.shape.n == 4
    assert np.all(np.abs(control.zeros(fast.design)) < 10.0)
    assert np.max(np.abs(control.zeros(plain.design))) > 30.0
    dc = [float(np.real(control.evalfr(m.design, 0))) for m in (plain, fast)]
    assert dc[1] == pytest.approx(dc[0], rel=1e-9)
    assert fast.reduction_bound > plain.reduction_bound
    for value, rule in (("-1.0", "must be > 0"), ('"x"', "must be a number")):
        bad = text.replace("fastest_zero = 10000.0", f"fastest_zero = {value}")
        with pytest.raises(CaseError, match=rf"\[reduction\]\.fastest_zero: {rule}"):
            parse(bad, "vcm.toml")


def _stage_in(time: str, output: str) -> str:
    """examples/cases/stage.toml with its physical quantities rewritten in other units."""
    t_scale = {"s": 1.0, "ms": 1e3}[time]
    y_scale = {"mm": 1.0, "um": 1e3, "nm": 1e6}[output]
    text = (EXAMPLES / "stage.toml").read_text()
    text = text.replace('time = "s"', f'time = "{time}"').replace(
        'output = "mm"', f'output = "{output}"'
    )
    # modal constants: output per input per time^2; frequencies per time
    text = text.replace(
        "residues = [2.0e4, -4.0e3]",
        f"residues = [{2.0e4 * y_scale / t_scale**2!r}, {-4.0e3 * y_scale / t_scale**2!r}]",
    )
    text = text.replace("omegas = [0.0, 1885.0]", f"omegas = [0.0, {1885.0 / t_scale!r}]")
    times = (("horizon", "0.050"), ("dt", "1e-5"), ("time", "0.020"), ("t_on", "0.030"),
             ("t_on", "0.025"), ("ts", "1e-5"))  # fmt: skip
    for key, value in times:
        old = re.search(rf"\n{key} = {re.escape(value)}\s", text)
        assert old, (key, value)
        text = text.replace(old[0], f"\n{key} = {float(value) * t_scale!r}{old[0][-1]}")
    text = text.replace("height = 1.0", f"height = {y_scale!r}")
    text = text.replace("constant = 0.002", f"constant = {0.002 * y_scale!r}")
    return text.replace(
        "sin_terms = [[0.001, 50.0]]", f"sin_terms = [[{0.001 * y_scale!r}, {50.0 / t_scale!r}]]"
    )


def test_same_plant_in_other_units_gives_the_same_physical_response() -> None:
    from darcgen.cases import runs

    a = parse(_stage_in("s", "um"), "a.toml").build()
    b = parse(_stage_in("ms", "nm"), "b.toml").build()
    np.testing.assert_allclose(b.P, a.P, rtol=1e-9, atol=1e-12)
    ma = runs.metrics(a, runs.run(a))
    mb = runs.metrics(b, runs.run(b))
    assert ma["e_M"] is not None
    for key, unit in runs.METRICS.items():
        factor = 1e3 if unit == "output" else 1.0  # um -> nm
        scale = ma["e_M"] * 1e3 if unit == "output" else abs(ma[key])
        assert mb[key] == pytest.approx(ma[key] * factor, rel=1e-6, abs=1e-6 * scale), key


# -- references ----------------------------------------------------------------------------------


def test_step_reference_derivatives_are_consistent() -> None:
    model = parse(case_text({'kind = "min_jerk"': 'kind = "step"',
                             "time = 2.0": "at = 0.5\nprefilter_order = 3\nbandwidth = 4.0"}),
                  "t.toml").build()  # fmt: skip
    signal = model.reference().signal(4)
    t = np.linspace(0.0, 5.0, 20001)
    y = signal(t)
    assert y[0, -1] == pytest.approx(1.0, abs=1e-4) and np.all(y[:, t < 0.5] == 0.0)
    for j in range(3):
        np.testing.assert_allclose(np.gradient(y[j], t)[t > 0.6], y[j + 1][t > 0.6], atol=2e-3)


# -- the shipped cases ---------------------------------------------------------------------------


def test_vcm_case_is_the_study() -> None:
    from darcgen.study.plants import design_model

    model = load(CASES_DIR / "vcm.toml").build()
    assert model.shape.tag == "n4r1k1" and model.truth.nstates == 12
    np.testing.assert_allclose(model.theta, design_model().theta, rtol=1e-8)
    report = model.report()
    assert report["minimum phase over box"].certified and report["A0 Hurwitz"].certified


@pytest.mark.parametrize(("table", "file"), [(table, file) for table, files in GAIN_CASES.items()
                                            for file in files])  # fmt: skip
def test_study_gain_sets_are_shipped_cases(table: str, file: str) -> None:
    """Each gain set of the VCM study is a shipped case: it builds, and the study's P of that
    set is the case workflow's P (one source, two readers)."""
    from darcgen.study.gains import gain_sets
    from darcgen.study.vcm import Study

    model = load(CASES_DIR / file).build()
    assert model.truth.nstates == 12
    study = Study.default()
    P = gain_sets()[table][model.case.k].parameters(model.shape, study.design.theta, study.box)
    np.testing.assert_allclose(P, model.P, rtol=1e-9, atol=0.0)


def test_example_case_builds() -> None:
    model = load(EXAMPLES / "stage.toml").build()
    assert model.shape.tag == "n4r2k1p1l0"


def _low_frequency_gain(sys, integrators: int) -> float:
    """lim s^integrators G(s) as s -> 0, from the transfer function's lowest coefficients."""
    import control

    tf = control.ss2tf(sys)
    num, den = np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])
    return float(num[-1] / den[-1 - integrators])


@pytest.mark.parametrize(("file", "tag", "gain"), [
    ("process_heater.toml", "n3r3k0", (0, 0.8)),       # degC per % of valve
    ("flex_axis.toml", "n4r2k1", (2, 5.0)),            # 5e3 mm/s^2/A = 5 um/ms^2/A
    ("rotary_table.toml", "n3r3k0p2l0", (1, 1.0)),         # 1000 deg/s/V = 1 deg/ms/V
    ("maglev.toml", "n2r2k0", (0, -24525.0 / 44.29**2 / 1e3)),  # mm/mA: an unstable pole
    ("thermal_block.toml", "n1r1k0", (0, 0.6)),        # degC per % of duty, first order
    # m/s per % of drive; the Hankel model of a stable plant keeps its DC gain only to within
    # the error bound (4.3e-4, 2 %): 0.2 % here
    ("conveyor.toml", "n3r3k0p1l0", (0, 1.111 / (0.6667 * 3.333 * 25.0), 3e-3)),
])  # fmt: skip
def test_bring_your_own_plant_examples_design(tmp_path: Path, file: str, tag: str,
                                              gain: tuple[float, ...]) -> None:  # fmt: skip
    """The examples written from a user's side (a minutes-slow process in degC and %, a
    flexible axis through a reduction, a table with a matched disturbance and a delay, an
    open-loop unstable maglev, a first-order heated block, a conveyor with dead time, a load
    and a reduction behind the sampler lag) build and design; the design model
    keeps the plant's low-frequency gain in internal units (through the reduction and
    fastest_zero for the axis), and its files are the design's."""
    from darcgen.cases.design import design_files, design_names

    model = load(EXAMPLES / file).build()
    assert model.shape.tag == tag
    integrators, expected, *reduced = gain
    assert _low_frequency_gain(model.design, integrators) == pytest.approx(
        expected, rel=reduced[0] if reduced else 1e-6)
    assert _low_frequency_gain(model.truth, integrators) == pytest.approx(expected, rel=1e-6)
    files = design_files(model, model.report())
    assert sorted(files) == sorted(design_names(model.case.name, identifier=False))


# -- float firmware ------------------------------------------------------------------------------


def test_float_step_matches_double_in_scaled_units(requires_cc: str) -> None:
    """The firmware VCM case (sampled at Ts = 25 us) through the float C _step: every metric
    within 1 % of the double build (its gains were searched to agree within 0.3 %)."""
    from darcgen.cases import runs
    from darcgen.pipeline import build_controller

    model = load(CASES_DIR / "vcm_firmware.toml").build()
    assert model.simulation().mode == "sampled" and model.simulation().ts == pytest.approx(0.025)
    double = runs.metrics(model, runs.run(model))
    single_ctl = build_controller(model.shape, model.case.name, float_build=True)
    single = runs.metrics(model, runs.run(model, ctl=single_ctl))
    for key in ("e_M", "L2_e", "L2_u"):
        assert double[key] is not None and single[key] is not None
        assert single[key] == pytest.approx(double[key], rel=0.01), key


def test_params_header_compiles_and_round_trips(requires_cc: str, tmp_path: Path) -> None:
    from darcgen.cases.design import design_files

    model = parse(BASE, "t.toml").build()
    files = design_files(model, model.report())
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    name = model.case.name
    main = tmp_path / "main.c"
    main.write_text(
        f'#include <stdio.h>\n#include "{name}_params.h"\n#include "{name}_float_params.h"\n'
        f"int main(void) {{ const double *p = (const double *)&{name.upper()}_PARAMS;\n"
        f'  for (int i = 0; i < {name.upper()}_NP; ++i) printf("%.17g\\n", p[i]);\n'
        f"  return (int)({name.upper()}_FLOAT_PARAMS.r[0] != 10.0F); }}\n"
    )
    exe = tmp_path / "main"
    subprocess.run([requires_cc, "-std=c99", "-Wall", "-Werror", "-o", str(exe), str(main)],
                   check=True, cwd=tmp_path)  # fmt: skip
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    assert [float(v) for v in out.split()] == model.P.tolist()


@pytest.mark.parametrize(("gain", "expected"), [
    ("5e38", "darc_case_float_params.h: theta_min holds 4e+38, out of the range of float"),
    ("5e-320", "darc_case_params.h: DARC_CASE_DISCRETE.c holds inf, out of the range of double"),
])  # fmt: skip
def test_params_header_refuses_a_value_its_type_cannot_hold(gain: str, expected: str) -> None:
    """A header the compiler would reject (4e38F overflows float; prepare's 1 / b_m^2 of a b_m
    of 4e-320 is inf, and `inf` is no C literal) is one error line, not a written file."""
    from darcgen.cases.design import design_files

    text = case_text({"gain = 5.0": f"gain = {gain}", "dt = 0.01": "dt = 0.01\nts = 0.01"})
    model = parse(text, "t.toml").build()
    with pytest.raises(CaseError, match=re.escape(f"t.toml: [units]: {expected}; choose")):
        design_files(model, model.report())


def test_a_float_run_refuses_a_p_float_cannot_hold(tmp_path: Path, capsys) -> None:
    """simulate --float and montecarlo --float would run another controller (inf where P has
    5e38): one error line, the same rule as the float header's, before anything runs."""
    from darcgen.cases import runs
    from darcgen.cli.main import main

    text = case_text({"gain = 5.0": "gain = 5e38"})
    model = parse(text, "t.toml").build()
    rule = re.escape("t.toml: [units]: the float build: theta_min holds 4e+38, out of the "
                     "range of float; choose internal units")  # fmt: skip
    with pytest.raises(CaseError, match=rule):
        runs.float_run(model, {})
    with pytest.raises(CaseError, match=rule):
        runs.montecarlo(model, 2, 1, float_build=True)
    path = tmp_path / "t.toml"
    path.write_text(text)
    out = tmp_path / "sim"
    assert main(["simulate", str(path), "--float", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the float build: theta_min holds" in err
    assert not out.exists()
    parse(case_text({}), "t.toml").build().check_float_range()  # BASE's numbers: held


#: BASE with a 10th-order modal plant near 1 rad/s, sampled at 1e-4 s: the ts^10 / 10! entries
#: of its discretization (about 3e-47) are below float's least denormal.
TENTH_ORDER = case_text({
    "poles = [[-1.0, 2.0]]\ngain = 5.0": "residues = [1.0e4, 2.0e3, 1.5e3, 1.0e3, 5.0e2]\n"
    "omegas = [1.0, 1.5, 2.0, 2.5, 3.0]\nzetas = [0.5, 0.05, 0.04, 0.03, 0.02]",
    "observer_poles = [-4.0, -5.0]": f"observer_poles = {[-5.0 - 0.5 * i for i in range(10)]}",
    "gamma = [0.01, 0.01, 0.01]": f"gamma = {[0.0] * 19}",
    "dt = 0.01": "dt = 0.01\nts = 1e-4",
})  # fmt: skip


def test_float_params_header_writes_an_underflowing_discretization_entry_as_zero(
        requires_cc: str, tmp_path: Path) -> None:  # fmt: skip
    """2.75e-47F is an error under -Werror (gcc: truncated to zero; clang: too small for float):
    an entry of D that float cannot hold is the 0 it would hold."""
    from darcgen.build.compiler import FLOAT_FLAGS, STRICT_FLAGS
    from darcgen.cases.design import params_header
    from darcgen.design import derive
    from darcgen.discretization import discretization
    from darcgen.emit import render

    model = parse(TENTH_ORDER, "t.toml").build()
    D = discretization(model.shape, model.P, model.simulation().ts)
    assert np.any((D != 0) & (D.astype(np.float32) == 0))  # the case has such entries
    design = derive(model.shape)
    files = render(design, "darc_case_float", ("c",), float_build=True)
    files["darc_case_float_params.h"] = params_header(model, design, "darc_case_float", True)
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    literals = [float(v) for v in re.findall(r"([-+0-9.e]+)F\b", files["darc_case_float_params.h"])]
    assert 0.0 in literals and all(v == 0 or abs(v) >= 1.4e-45 for v in literals)
    main = tmp_path / "main.c"
    main.write_text('#include "darc_case_float_params.h"\n'
                    "int main(void) { return darc_case_float_check_params(&DARC_CASE_FLOAT_PARAMS)"
                    " + (int)DARC_CASE_FLOAT_DISCRETE.ts; }\n")  # fmt: skip
    subprocess.run([requires_cc, *STRICT_FLAGS, *FLOAT_FLAGS, "-c", "-o", str(tmp_path / "m.o"),
                    str(main)], check=True, cwd=tmp_path)  # fmt: skip


def test_multirate_steps_the_controller_at_ts_over_m() -> None:
    """[simulation].multirate = 4 at Ts = 0.04: the exact step's matrices in the params header
    are those of a case sampled at 0.01 (the controller's step), and the run updates the input
    at 0.01 while the controller reads y at 0.04 only (so the runs differ)."""
    from darcgen.cases import runs
    from darcgen.cases.design import params_header
    from darcgen.design import derive

    models = [parse(case_text({"dt = 0.01": f"dt = 0.01\n{ts}"}), "t.toml").build()
              for ts in ("ts = 0.04\nmultirate = 4", "ts = 0.01")]  # fmt: skip
    sims = [m.simulation() for m in models]
    assert (sims[0].multirate, sims[0].update, sims[1].update) == (4, 0.01, 0.01)
    headers = [params_header(m, derive(m.shape), "darc_case", False) for m in models]
    assert ".ts = 0.01," in headers[0] and ".ts = 0.01," in headers[1]
    # how often to step is the header's too: the two were the same header, and firmware that
    # stepped the multirate case once per Ts with it ran its controller at a quarter the speed
    assert "#define DARC_CASE_MULTIRATE 4\n" in headers[0]
    assert "#define DARC_CASE_MULTIRATE 1\n" in headers[1]
    assert "Ts = 0.04 s, then call darc_case_step_rk4 DARC_CASE_MULTIRATE times" in headers[0]
    drop = re.compile(r"/\* The case's loop.*\n#define DARC_CASE_MULTIRATE \d\n")
    assert drop.sub("", headers[0]) == drop.sub("", headers[1])
    four, one = (runs.run(m) for m in models)
    assert four.dt == one.dt == 0.01 and four.time.size == one.time.size == 501
    assert four.stable and not np.allclose(four.u, one.u)


@pytest.mark.parametrize(("value", "sampled", "expected"), [
    ("2", False, "[simulation].multirate: needs mode = 'sampled' (it divides the sample's input "
                 "updates): set [simulation].ts or remove multirate"),
    ("0", True, "[simulation].multirate: must be >= 1, got number 0"),
    ("17", True, "[simulation].multirate: must be <= 16, got number 17"),
    ("1.5", True, "[simulation].multirate: must be an integer, got"),
])  # fmt: skip
def test_multirate_rules(value: str, sampled: bool, expected: str) -> None:
    ts = "ts = 0.04\n" if sampled else ""
    assert expected in error_of(case_text({"dt = 0.01": f"dt = 0.01\n{ts}multirate = {value}"}))


def test_vcm_case_reproduces_the_study() -> None:
    """The shipped case file and `darcgen vcm` are two paths to the same first-order D-ARC run
    on the 12th-order plant: the same metrics."""
    from darcgen.cases import runs
    from darcgen.study import vcm

    model = load(CASES_DIR / "vcm.toml").build()
    from_case = runs.metrics(model, runs.run(model))
    study = vcm.Study.default()
    m = vcm.simulate_case(study, 1, study.full, label="full").metrics
    for key, value in (("e_M", m.e_M_um), ("L2_e", m.L2_e_um), ("L2_u", m.L2_u_V)):
        assert from_case[key] == pytest.approx(value, rel=1e-6), key


# -- extends -------------------------------------------------------------------------------------


def test_firmware_case_extends_the_vcm_case() -> None:
    base, firmware = (load(CASES_DIR / f).build() for f in ("vcm.toml", "vcm_firmware.toml"))
    assert firmware.case.name == "vcm_firmware" and base.case.name == "vcm"
    np.testing.assert_array_equal(firmware.truth.A, base.truth.A)  # inherited [plant]
    assert firmware.case.reference == base.case.reference
    assert firmware.simulation().mode == "sampled" and base.simulation().mode == "continuous"
    assert not np.array_equal(firmware.P, base.P)  # its own [gains]


def test_extends_replaces_whole_tables(tmp_path: Path) -> None:
    (tmp_path / "base.toml").write_text(BASE)
    child = tmp_path / "child.toml"
    child.write_text('[case]\nextends = "base.toml"\n\n[simulation]\nhorizon = 3.0\ndt = 0.02\n')
    case = load(child)
    assert case.name == "child"
    assert (case.simulation.horizon, case.simulation.dt) == (3.0, 0.02)
    assert case.simulation.samples == 100  # the base's table is not merged key by key
    assert case.gains == parse(BASE, "base.toml").gains


def test_a_rule_an_inherited_table_breaks_names_the_file_that_holds_it(tmp_path: Path) -> None:
    """At parse time the message names the base (where the table is written); at build time
    the child, with a note that the table is the base's and how to replace it."""
    (tmp_path / "base.toml").write_text(BASE.replace("dt = 0.01\n", "dt = -0.01\n"))
    child = tmp_path / "child.toml"
    child.write_text('[case]\nextends = "base.toml"\n')
    with pytest.raises(CaseError, match=r"^base.toml \(extended by child.toml\): \[simulation\]"
                                        r".dt: must be > 0"):  # fmt: skip
        load(child)
    (tmp_path / "base.toml").write_text(BASE.replace("gamma = [0.01, 0.01, 0.01]",
                                                     "gamma = [0.01, 0.01]"))  # fmt: skip
    with pytest.raises(CaseError) as caught:
        load(child).build()
    assert str(caught.value) == (
        "child.toml: [gains].gamma: must have n_theta = 3 entries, got 2 ([gains] is base.toml's,"
        " which this file extends: give a [gains] table here to replace it)")
    child.write_text('[case]\nextends = "base.toml"\n\n' + BASE[BASE.index("[gains]"):
                                                            BASE.index("[reference]")])
    load(child).build()  # its own [gains]: the base's is not read


@pytest.mark.parametrize(
    ("extends", "expected"),
    [
        ('"missing.toml"', "child.toml: [case].extends: cannot read"),
        ('"chain.toml"', "[case].extends: chain.toml extends another file itself"),
        # it said "child.toml extends another file itself"
        ('"child.toml"', "child.toml: [case].extends: child.toml extends itself; name the case "
                         "file it builds on"),
        ('"./sub/../child.toml"', "[case].extends: ./sub/../child.toml extends itself"),
        ("3", "[case].extends: must be a file name, got number 3"),
        ('"bad.toml"', "bad.toml: TOML syntax error"),
    ],
)
def test_extends_errors(tmp_path: Path, extends: str, expected: str) -> None:
    (tmp_path / "chain.toml").write_text('[case]\nextends = "other.toml"\n')
    (tmp_path / "bad.toml").write_text("[units\n")
    (tmp_path / "sub").mkdir()
    child = tmp_path / "child.toml"
    child.write_text(f"[case]\nextends = {extends}\n")
    with pytest.raises(CaseError) as info:
        load(child)
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_extends_needs_a_file() -> None:
    with pytest.raises(CaseError, match=r"\[case\].extends: needs the case to be read from a file"):
        parse('[case]\nextends = "vcm.toml"\n', "t.toml")


#: BASE on the design model behind [design].sampler_lag: n = 3, rho = 3, so N = 3 gains.
LAG_EDITS = {"observer_poles = [-4.0, -5.0]": "observer_poles = [-4.0, -5.0, -6.0]",
             "gamma = [0.01, 0.01, 0.01]": "gamma = [0.01, 0.01, 0.01, 0.01]",
             "f = [1.0, 2.0]": "f = [1.0, 2.0, 3.0]", "g = [0.0, 0.0]": "g = [0.0, 0.0, 0.0]",
             "kappa = [0.0, 0.0]": "kappa = [0.0, 0.0, 0.0]",
             "d = [0.0, 0.0]": "d = [0.0, 0.0, 0.0]", "r = [10.0, 10.0]": "r = [10.0, 10.0, 10.0]"}


def _response(sys: object, w: np.ndarray) -> np.ndarray:
    a, b, c, d = (np.asarray(getattr(sys, m), dtype=float) for m in "ABCD")
    eye = np.eye(a.shape[0])
    return np.array([(c @ np.linalg.solve(1j * x * eye - a, b) + d).item() for x in w])


@pytest.mark.parametrize("lag", ["0.05", "true"])
def test_sampler_lag_design_model_is_plant_times_lag(lag: str) -> None:
    """The lagged design model has one order and one relative degree more, and its frequency
    response equals the plain design model's times 1 / (1 + j w tau) (method.md §22)."""
    sim = "[simulation]\nhorizon = 5.0\ndt = 0.01\n"
    timing = sim + "ts = 0.04\ncompute_delay = 0.01\n"
    plain = parse(case_text({sim: timing}), "t.toml").build()
    edits = {**LAG_EDITS, "k = 0": f"k = 0\nsampler_lag = {lag}", sim: timing,
             "gain = 5.0": "gain = 5.0\ndelay = 0.005"}
    lagged = parse(case_text(edits), "t.toml").build()
    tau = 0.05 if lag == "0.05" else 0.04 / 2 + 0.01 + 0.005
    assert (lagged.shape.n, lagged.shape.rho) == (plain.shape.n + 1, plain.shape.rho + 1)
    w = np.logspace(-2, 3, 11)
    np.testing.assert_allclose(_response(lagged.truth, w), _response(plain.truth, w), rtol=1e-12)
    np.testing.assert_allclose(_response(lagged.design, w),
                               _response(plain.design, w) / (1.0 + 1j * w * tau), rtol=1e-12)
    assert min(np.linalg.eigvals(lagged.design.A).real) == pytest.approx(-1.0 / tau, rel=1e-12)


def test_sampler_lag_leaves_the_truths_load_as_it_is() -> None:
    """The truth's response to the basis' load, D(s)/A(s) Lambda, is the same with and without
    the sampler lag: a conveyor's load (sigma = -10 % through d = 0.04) reached y as -0.068 m/s
    by 1 s after its onset without the lag and -0.014 m/s with sampler_lag = true, A(s) having
    taken the lag's pole (the QA pass), though the lag changes the design model alone."""
    plain = parse(case_text(BASIS_EDITS, BASIS_TABLE), "t.toml").build()
    edits = {**LAG_EDITS, **BASIS_EDITS, "k = 0": "k = 0\np = 2\nsampler_lag = 0.05",
             "gamma = [0.01, 0.01, 0.01]": "gamma = [0.01, 0.01, 0.01, 0.01, 1.0, 1.0]"}
    lagged = parse(case_text(edits, BASIS_TABLE), "t.toml").build()
    t = np.linspace(0.0, 5.0, 11)
    load, lagged_load = plain.output_disturbance(), lagged.output_disturbance()
    assert load is not None and lagged_load is not None
    assert np.max(np.abs(load(t))) > 0.05
    np.testing.assert_allclose(lagged_load(t), load(t), rtol=1e-9, atol=1e-12)


def test_a_box_family_of_a_lagged_design_is_refused() -> None:
    """A box family's members have the design model's structure, so with [design].sampler_lag
    each held the lag on top of the truth's delay (the QA pass's conveyor: a 0.305 s lag and
    its 0.3 s dead time in every Monte Carlo and tuning plant); a modal family perturbs the
    truth and is drawn."""
    lagged = parse(case_text({**LAG_EDITS, "k = 0": "k = 0\nsampler_lag = 0.05"}),
                   "t.toml").build()  # fmt: skip
    with pytest.raises(CaseError, match=r"t.toml: \[design\].sampler_lag: the box family draws "
                                        "plants of the design model's structure"):
        lagged.plant_sample(0)
    edits = {**LAG_EDITS, "k = 0": "k = 0\nsampler_lag = 0.05",
             "dt = 0.01": 'dt = 0.01\nfamily = "modal"'}
    modal = parse(case_text(edits), "t.toml").build()
    assert modal.plant_sample(0).nstates == 2  # the truth's order, no lag


@pytest.mark.parametrize(("value", "append", "expected"), [
    ("true", "", "[design].sampler_lag: = true is the hold's lag Ts / 2 and needs the sampling "
                 "period: set [simulation].ts"),
    ("-0.1", "", "[design].sampler_lag: must be > 0, got -0.1"),
    ('"half"', "", "[design].sampler_lag: must be a number, got"),
])
def test_sampler_lag_rules(value: str, append: str, expected: str) -> None:
    assert expected in error_of(case_text({**LAG_EDITS, "k = 0": f"k = 0\nsampler_lag = {value}"},
                                          append))  # fmt: skip


def test_summary_names_the_sampler_lag(capsys: pytest.CaptureFixture[str]) -> None:
    from darcgen.cli.common import describe

    text = case_text({**LAG_EDITS, "k = 0": "k = 0\nsampler_lag = 0.05"})
    describe(parse(text, "t.toml").build())
    line = capsys.readouterr().out
    assert "behind the sampler lag tau = 0.05 s; shape (n, rho, k) = (3, 3, 0)" in line

"""contract.md's firmware loop, written in C against the files `darcgen design CASE` writes and
nothing else (the params header's P, THETA_HAT0, DISCRETE and MULTIRATE): its inputs equal
`darcgen simulate`'s for the same case, single rate and multirate."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from darcgen.build.compiler import STRICT_FLAGS
from darcgen.cases import load
from darcgen.cases.design import design_files
from darcgen.cases.runs import run
from darcgen.simulation.engine import plant_matrices, sampled_plant
from darcgen.simulation.signals import sample

STAGE = Path(__file__).resolve().parents[1] / "examples" / "cases" / "stage.toml"

#: The loop of contract.md "What firmware does" (NAME / UNAME: the case's name), the plant a
#: ZOH at Ts / M from a file of doubles: n, steps, Ad, Bd, C, D, then yr, q, w per update.
DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "NAME_params.h"

#define M UNAME_MULTIRATE
static double *take(FILE *f, long n)
{
    double *p = malloc(sizeof(double) * (size_t)(n > 0 ? n : 1));
    if (p == NULL || (long)fread(p, sizeof(double), (size_t)n, f) != n) exit(3);
    return p;
}

int main(int argc, char **argv)
{
    FILE *f = argc == 3 ? fopen(argv[1], "rb") : NULL, *o = f ? fopen(argv[2], "wb") : NULL;
    double *head = take(f, 2);
    const int n = (int)head[0];
    const long steps = (long)head[1];
    double *a = take(f, (long)n * n), *b = take(f, n), *c = take(f, n), *d = take(f, 1);
    double *yr = take(f, (steps + 1) * UNAME_NYR), *q = take(f, (steps + 1) * UNAME_NQ);
    double *w = take(f, steps + 1), *xp = calloc((size_t)n, sizeof(double));
    double *next = calloc((size_t)n, sizeof(double)), u_prev = 0.0, y = 0.0;
    NAME_real x0[UNAME_NX] = {0}, x[UNAME_NX], xc[UNAME_NX] = {0}, yr_j[UNAME_NYR], u;
    NAME_real q_j[UNAME_NQ > 0 ? UNAME_NQ : 1] = {0};
    long j;
    int i, k;

    if (o == NULL) return 1;
    if (NAME_check_params(&UNAME_PARAMS) != UNAME_OK) return 2;
    for (i = 0; i < UNAME_NTHETA; ++i) x0[UNAME_X_THETA_HAT + i] = UNAME_THETA_HAT0[i];
    for (j = 0; j <= steps; ++j) {
        double y_now = *d * u_prev + w[j];
        for (i = 0; i < n; ++i) y_now += c[i] * xp[i];
        if (j % M == 0) { /* the sample: y, yr and q read, held over the M updates */
            y = y_now;
            for (i = 0; i < UNAME_NYR; ++i) yr_j[i] = (NAME_real)yr[j * UNAME_NYR + i];
            for (i = 0; i < UNAME_NQ; ++i) q_j[i] = (NAME_real)q[j * UNAME_NQ + i];
        }
        if (j == 0) NAME_init_chain(&UNAME_PARAMS, x0, (NAME_real)y, yr_j, q_j, x);
        if (STEP != UNAME_OK) return 4;
        fwrite(&u, sizeof u, 1, o);
        for (i = 0; i < n; ++i) {
            next[i] = b[i] * (double)u;
            for (k = 0; k < n; ++k) next[i] += a[i * n + k] * xp[k];
        }
        for (i = 0; i < n; ++i) xp[i] = next[i];
        u_prev = (double)u;
    }
    fclose(o);
    return 0;
}
"""

STEPS = {
    "rk4": "NAME_step_rk4_compensated(&UNAME_PARAMS, x, xc, (NAME_real)y, yr_j, q_j, "
           "UNAME_DISCRETE.ts, &u)",
    "exact": "NAME_step_compensated(&UNAME_PARAMS, &UNAME_DISCRETE, x, xc, (NAME_real)y, yr_j, "
             "q_j, &u)",
}  # fmt: skip


@pytest.mark.parametrize("changes", [
    {},
    {"ts": 2e-5, "multirate": 2, "step_method": "exact"},
], ids=["single-rate-rk4", "multirate-2-exact"])  # fmt: skip
def test_the_contract_loop_in_c_gives_simulates_input(changes, requires_cc, tmp_path):
    """The multirate case stepped once per Ts with its header (the loop contract.md described
    before) diverged; M steps per sample with y held, as the header's MULTIRATE says, is the
    simulator's run to rounding."""
    model = load(STAGE).build().with_simulation(horizon=0.01, **changes)
    name, sim, s = model.case.name, model.simulation(), model.shape
    for file, text in design_files(model, model.report()).items():
        (tmp_path / file).write_text(text)
    step = STEPS[sim.step_method].replace("UNAME", name.upper()).replace("NAME", name)
    source = DRIVER.replace("STEP", step).replace("UNAME", name.upper()).replace("NAME", name)
    (tmp_path / "driver.c").write_text(source)
    exe = tmp_path / "driver"
    subprocess.run([requires_cc, *STRICT_FLAGS, "-O2", "-o", str(exe), "driver.c", f"{name}.c"],
                   cwd=tmp_path, check=True)  # fmt: skip

    h = sim.update
    a, b, c, d = plant_matrices(model.truth)
    a, b, c, d, _ = sampled_plant(a, b, c, d, h, 0.0, np.zeros(a.shape[0]), 0.0)
    steps = int(round(sim.horizon / h))
    grid = np.arange(steps + 1) * h
    signals = [sample(model.reference().signal(s.nyr), grid, s.nyr, "reference").T,
               sample(model.basis(), grid, s.nq, "disturbance").T,
               sample(model.output_disturbance(), grid, None, "output_disturbance")]  # fmt: skip
    with (tmp_path / "inputs.bin").open("wb") as fh:
        for part in ([a.shape[0], steps], a, b, c, [d], *signals):
            np.ascontiguousarray(part, dtype=float).tofile(fh)
    subprocess.run([str(exe), "inputs.bin", "u.bin"], cwd=tmp_path, check=True)
    u = np.fromfile(tmp_path / "u.bin")
    want = run(model).u
    assert u.shape == want.shape == (steps + 1,)
    assert np.max(np.abs(u - want)) <= 1e-9 * np.max(np.abs(want))

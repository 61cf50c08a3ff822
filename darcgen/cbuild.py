"""Compile generated C into a cached shared library and drive it from Python through ctypes.

The generated C99 pair ``<name>.h/.c`` (contract.md) is the code that ships to firmware, so the
simulator should exercise *that* code, not a Python imitation of it.  This module

* finds a C compiler (:func:`find_compiler`),
* compiles sources into a shared library in a content-addressed cache (:func:`compile_shared`),
  so an unchanged design is compiled once per machine, and concurrent builds cannot corrupt it,
* emits a small fixed C *harness* (:func:`harness_source`) that runs a whole closed loop
  (controller ``<name>_step`` or ``<name>_rhs`` against a linear plant) in C, because a Python
  loop costs tens of microseconds per call while one controller sample costs well under one,
* wraps a loaded library in :class:`CController`, which has the same methods as the NumPy
  module of a design, so :mod:`darcgen.simulate` can use either.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .exceptions import CompilerError, ParameterError, ShapeError
from .shape import Shape

__all__ = [
    "DEFAULT_FLAGS",
    "CController",
    "HarnessInput",
    "HarnessRun",
    "cache_dir",
    "compile_shared",
    "find_compiler",
    "harness_source",
]

log = logging.getLogger(__name__)

#: Flags used unless the caller passes its own.  ``-ffp-contract=off`` forbids fused
#: multiply-adds, so compiled C rounds like NumPy does and the two agree to ~1e-15; the two
#: ``-Werror=`` flags turn the mistakes that silently corrupt a ctypes call (a float/double
#: pointer mix-up, an undeclared function) into compile errors on every compiler version.
DEFAULT_FLAGS: tuple[str, ...] = (
    "-O2",
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-pedantic",
    "-ffp-contract=off",
    "-Werror=incompatible-pointer-types",
    "-Werror=implicit-function-declaration",
)

#: Macro defined for a float build (``float_build=True``).  Generated code and the harness
#: select ``float`` as their real type when it is set.
FLOAT_MACRO = "DARCGEN_FLOAT"

#: Bumped whenever the cache layout or the harness changes meaning, to invalidate old entries.
_CACHE_VERSION = "1"

_CANDIDATES = ("gcc", "clang", "cc")


# -- compiler discovery and the cache ---------------------------------------------------------


def find_compiler() -> str | None:
    """Return the C compiler command to use, or None when there is none.

    The ``CC`` environment variable wins (it may carry a launcher, e.g. ``"ccache gcc"``), then
    ``gcc``, ``clang`` and ``cc`` on ``PATH``.  None, rather than an exception, lets callers
    fall back to the NumPy controller on machines without a toolchain.

    Returns
    -------
    str or None
        A command line (split with :func:`shlex.split` before use) or None.
    """
    env = os.environ.get("CC", "").strip()
    if env:
        words = shlex.split(env)
        if words and shutil.which(words[0]):
            return env
        log.warning("CC=%r is not an executable on PATH; looking for gcc, clang, cc", env)
    for name in _CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def cache_dir() -> Path:
    """The directory of compiled libraries: ``$DARCGEN_CACHE`` or ``~/.cache/darcgen``."""
    env = os.environ.get("DARCGEN_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "darcgen"


def _compiler_identity(cc: str) -> str:
    """A cheap fingerprint of the compiler (resolved path, size, mtime).

    Asking the compiler for ``--version`` would cost a process start on every cache hit; the
    binary's identity changes whenever the compiler is upgraded, which is what matters.
    """
    words = shlex.split(cc)
    parts = []
    for word in words:
        resolved = shutil.which(word)
        if resolved:
            real = os.path.realpath(resolved)
            st = os.stat(real)
            parts.append(f"{real}:{st.st_size}:{st.st_mtime_ns}")
        else:
            parts.append(word)
    return " ".join(parts)


def _read_sources(sources: Mapping[str, str] | Iterable[str | os.PathLike[str]]) -> dict[str, str]:
    if isinstance(sources, Mapping):
        files = {str(k): str(v) for k, v in sources.items()}
    else:
        if isinstance(sources, str | os.PathLike):
            sources = [sources]
        files = {}
        for item in sources:
            path = Path(item)
            try:
                files[path.name] = path.read_text()
            except OSError as exc:
                raise CompilerError(f"cannot read C source {path}: {exc}") from exc
    for fname in files:
        if Path(fname).name != fname:
            raise CompilerError(f"source name {fname!r} must be a plain file name, no directories")
    if not any(f.endswith(".c") for f in files):
        raise CompilerError(f"no .c file among the sources {sorted(files)}")
    return files


def _first_error_line(stderr: str) -> str:
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    for ln in lines:
        if "error" in ln.lower():
            return ln
    return lines[0] if lines else "(no diagnostic output)"


def _lib_suffix() -> str:
    if sys.platform == "darwin":
        return ".dylib"
    if sys.platform.startswith("win"):
        return ".dll"
    return ".so"


def _run_compiler(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """The one place a compiler process is started (tests patch it to prove cache hits)."""
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)


def compile_shared(
    sources: Mapping[str, str] | Iterable[str | os.PathLike[str]],
    name: str,
    cc: str | None = None,
    flags: Sequence[str] = DEFAULT_FLAGS,
    float_build: bool = False,
    *,
    cache: str | os.PathLike[str] | None = None,
) -> Path:
    """Compile C sources into a shared library in the content-addressed cache.

    The library's file name carries the sha256 of everything that determines its bytes (source
    names and texts, compiler identity, flags, float build), so a cache hit needs no compiler and
    a changed design can never load a stale library.  The compiler writes into a private
    temporary directory and the result is moved into place with :func:`os.replace`, so readers
    and concurrent builders only ever see complete libraries.

    Parameters
    ----------
    sources
        ``{filename: text}`` (headers included so that ``#include "name.h"`` resolves), or paths
        to the files.  Every ``.c`` file is compiled; other files are only made available.
    name
        Library base name (``<name>-<hash>.so``).
    cc
        Compiler command; default :func:`find_compiler`.
    flags
        Compiler flags; ``-fPIC -shared -o <out> ... -lm`` are always added.
    float_build
        Define ``DARCGEN_FLOAT`` so the code is built with ``float`` as its real type.
    cache
        Cache directory; default :func:`cache_dir`.

    Returns
    -------
    pathlib.Path
        The shared library.

    Raises
    ------
    CompilerError
        No compiler, unreadable sources, or the compiler rejected the code (the message holds the
        compiler's first error line; ``exc.stderr`` holds its whole output).
    """
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise CompilerError(f"library name {name!r} must be a C identifier")
    files = _read_sources(sources)
    cc = cc or find_compiler()
    if cc is None:
        raise CompilerError("no C compiler found: set CC or install gcc or clang")
    all_flags = [*flags, *([f"-D{FLOAT_MACRO}=1"] if float_build else [])]

    digest = hashlib.sha256()
    for part in (_CACHE_VERSION, name, _compiler_identity(cc), "\0".join(all_flags), sys.platform):
        digest.update(part.encode())
        digest.update(b"\0\1")
    for fname in sorted(files):
        digest.update(fname.encode() + b"\0" + files[fname].encode() + b"\0\1")
    root = Path(cache) if cache is not None else cache_dir()
    target = root / f"{name}-{digest.hexdigest()[:32]}{_lib_suffix()}"
    if target.exists():
        return target

    root.mkdir(parents=True, exist_ok=True)
    build = Path(tempfile.mkdtemp(prefix=f".build-{name}-", dir=root))
    try:
        for fname, text in files.items():
            (build / fname).write_text(text)
        out = build / f"out{_lib_suffix()}"
        c_files = sorted(f for f in files if f.endswith(".c"))
        cmd = [*shlex.split(cc), *all_flags, "-fPIC", "-shared", "-o", out.name, *c_files, "-lm"]
        try:
            proc = _run_compiler(cmd, build)
        except OSError as exc:
            raise CompilerError(f"cannot run C compiler {cc!r}: {exc}") from exc
        if proc.returncode != 0 or not out.exists():
            err = CompilerError(
                f"C compiler {cc!r} rejected {name}: {_first_error_line(proc.stderr)}"
            )
            err.stderr = proc.stderr  # type: ignore[attr-defined]
            raise err
        if proc.stderr.strip():
            log.debug("compiler warnings for %s:\n%s", name, proc.stderr)
        os.replace(out, target)
    finally:
        shutil.rmtree(build, ignore_errors=True)
    return target


# -- the C harness ----------------------------------------------------------------------------

_HARNESS = r"""/* Closed-loop simulation harness for @name@: emitted by darcgen.cbuild, do not edit.
 *
 * Runs the controller against a linear SISO plant entirely in C so a simulation costs one
 * ctypes call.  The plant is always double; the controller keeps its own real type (taken
 * from the prototype of @name@_law, so a float build needs no separate harness).
 *
 * plant = [A (n*n, row-major) | B (n) | C (n) | D]; A, B are the ZOH-discretised Ad, Bd in
 * sampled mode and the continuous A, B in continuous mode.
 * iopt  = [n, steps, rec_every, i_theta, n_theta, i_u (-1 for k = 0), record_x, i_tmin,
 *          i_tmax, maxit];  dopt = [dt, max_abs, u_prev, tol].
 * info  <- [status (0 ok, 1 diverged, 2 algebraic loop unresolved), records, failing step].
 */
#include <math.h>
#include <stddef.h>
#include "@name@.h"

typedef __typeof__(@name@_law(0, 0, 0, 0, 0)) dg_real;

enum { DG_OK = 0, DG_DIVERGED = 1, DG_LOOP = 2 };

/* Signal samples s of yr (NYR per sample) and q (NQ per sample, NULL when NQ = 0). */
#define DG_YR(s) (yr + (s) * @NAME@_NYR)
#define DG_Q(s) (q ? q + (s) * @NAME@_NQ : NULL)

typedef struct {
    const @name@_params *P;
    const dg_real *pv;            /* P as a flat vector (contract.md: same layout) */
    long n, steps, rec, i_th, n_th, i_u, rec_x, i_tmin, i_tmax, maxit;
    const double *a, *b, *c;
    double d, dt, max_abs, u_prev, tol;
} dg_run;

static void dg_setup(dg_run *r, const @name@_params *P, const double *plant, const long *iopt,
                     const double *dopt)
{
    r->P = P;
    r->pv = (const dg_real *)(const void *)P;
    r->n = iopt[0]; r->steps = iopt[1]; r->rec = iopt[2] > 0 ? iopt[2] : 1;
    r->i_th = iopt[3]; r->n_th = iopt[4]; r->i_u = iopt[5]; r->rec_x = iopt[6];
    r->i_tmin = iopt[7]; r->i_tmax = iopt[8]; r->maxit = iopt[9];
    r->a = plant; r->b = plant + r->n * r->n; r->c = r->b + r->n; r->d = r->c[r->n];
    r->dt = dopt[0]; r->max_abs = dopt[1]; r->u_prev = dopt[2]; r->tol = dopt[3];
}

static double dg_dot(const double *a, const double *b, long n)
{
    double s = 0.0;
    long i;
    for (i = 0; i < n; ++i) s += a[i] * b[i];
    return s;
}

static int dg_finite_bounded(double v, double lim) { return isfinite(v) && fabs(v) <= lim; }

/* All states finite.  Size limits apply to y and u only: the states' sizes depend on the
 * realization and the units (u-chain derivatives scale with bandwidth^j), and the filter
 * states are bounded whenever y and u are. */
static int dg_state_ok(const dg_run *r, const dg_real *x, const double *xp)
{
    long i;
    for (i = 0; i < @NAME@_NX; ++i)
        if (!isfinite(x[i])) return 0;
    for (i = 0; i < r->n; ++i)
        if (!isfinite(xp[i])) return 0;
    return 1;
}

static void dg_record(const dg_run *r, long k, double y, double u, const dg_real *z,
                      const dg_real *x, double *y_out, double *u_out, double *z_out,
                      double *th_out, double *x_out)
{
    long i;
    y_out[k] = y;
    u_out[k] = u;
    for (i = 0; i < @NAME@_NSTEPS; ++i) z_out[k * @NAME@_NSTEPS + i] = (double)z[i];
    for (i = 0; i < r->n_th; ++i) th_out[k * r->n_th + i] = (double)x[r->i_th + i];
    if (r->rec_x && x_out)
        for (i = 0; i < @NAME@_NX; ++i) x_out[k * @NAME@_NX + i] = (double)x[i];
}

/* Measured output for controller state x and plant state xp.  For k >= 1, u is a state and y
 * is explicit; for k = 0 with D != 0, y = C xp + w + D law(y) is solved by one fixed-point
 * step followed by secant steps (exact after one secant step when law is affine in y). */
static int dg_output(const dg_run *r, const dg_real *x, const double *xp, const dg_real *yr,
                     const dg_real *q, double w, double *u_guess, double *y)
{
    double c0 = dg_dot(r->c, xp, r->n) + w;
    double y0, g0, y1, g1, y2, du;
    long it;
    if (r->i_u >= 0) { *y = c0 + r->d * (double)x[r->i_u]; return DG_OK; }
    if (r->d == 0.0) { *y = c0; return DG_OK; }
    y0 = c0 + r->d * *u_guess;
    du = r->d * (double)@name@_law(r->P, x, (dg_real)y0, yr, q);
    g0 = y0 - c0 - du;
    if (fabs(g0) <= r->tol * (fabs(y0) + fabs(c0) + fabs(du))) { *y = y0; return DG_OK; }
    y1 = y0 - g0;
    for (it = 0; it < r->maxit; ++it) {
        du = r->d * (double)@name@_law(r->P, x, (dg_real)y1, yr, q);
        g1 = y1 - c0 - du;
        if (!isfinite(g1)) return DG_LOOP;
        if (fabs(g1) <= r->tol * (fabs(y1) + fabs(c0) + fabs(du))) { *y = y1; return DG_OK; }
        if (g1 == g0) return DG_LOOP;
        y2 = y1 - g1 * (y1 - y0) / (g1 - g0);
        y0 = y1; g0 = g1; y1 = y2;
    }
    return DG_LOOP;
}

/* Joint derivative of (controller, plant) for continuous mode. */
static int dg_deriv(const dg_run *r, const dg_real *x, const double *xp, const dg_real *yr,
                    const dg_real *q, double w, double *u_guess, dg_real *xdot, double *xpdot,
                    double *y, double *u, dg_real *z)
{
    dg_real uu;
    long i;
    int st = dg_output(r, x, xp, yr, q, w, u_guess, y);
    if (st != DG_OK) return st;
    @name@_rhs(r->P, x, (dg_real)*y, yr, q, xdot, &uu, z);
    *u = (double)uu;
    *u_guess = *u;
    for (i = 0; i < r->n; ++i) xpdot[i] = dg_dot(r->a + i * r->n, xp, r->n) + r->b[i] * *u;
    return DG_OK;
}

/* Continuous mode: classical RK4 of plant and controller jointly at dt, theta_hat clamped into
 * its box after every step.  yr, q, w are sampled on the half-step grid t = i dt / 2.
 * work: 5 n doubles. */
int @name@_sim_continuous(const @name@_params *P, dg_real *x, double *xp, const double *plant,
                          const long *iopt, const double *dopt, const dg_real *yr,
                          const dg_real *q, const double *w, double *y_out, double *u_out,
                          double *z_out, double *th_out, double *x_out, long *info, double *work)
{
    dg_run r;
    dg_real k1[@NAME@_NX], k2[@NAME@_NX], k3[@NAME@_NX], k4[@NAME@_NX], xs[@NAME@_NX];
    dg_real z[@NAME@_NSTEPS], zs[@NAME@_NSTEPS];
    double *p1, *p2, *p3, *p4, *ps;
    double y = 0.0, u = 0.0, ys, us, ug, h, h2, h6;
    dg_real hr, h2r, h6r;
    long j, i, nrec = 0;
    int status = DG_OK;

    dg_setup(&r, P, plant, iopt, dopt);
    p1 = work; p2 = p1 + r.n; p3 = p2 + r.n; p4 = p3 + r.n; ps = p4 + r.n;
    h = r.dt; h2 = 0.5 * h; h6 = h / 6.0;
    hr = (dg_real)h; h2r = (dg_real)h2; h6r = (dg_real)h6;
    ug = r.u_prev;
    for (j = 0;; ++j) {
        if (!dg_state_ok(&r, x, xp)) { status = DG_DIVERGED; break; }
        status = dg_deriv(&r, x, xp, DG_YR(2 * j), DG_Q(2 * j), w[2 * j], &ug, k1, p1, &y, &u, z);
        if (status != DG_OK) break;
        if (!dg_finite_bounded(y, r.max_abs) || !dg_finite_bounded(u, r.max_abs)) {
            status = DG_DIVERGED;
            break;
        }
        if (j % r.rec == 0) dg_record(&r, nrec++, y, u, z, x, y_out, u_out, z_out, th_out, x_out);
        if (j == r.steps) break;

        for (i = 0; i < @NAME@_NX; ++i) xs[i] = x[i] + h2r * k1[i];
        for (i = 0; i < r.n; ++i) ps[i] = xp[i] + h2 * p1[i];
        status = dg_deriv(&r, xs, ps, DG_YR(2 * j + 1), DG_Q(2 * j + 1), w[2 * j + 1], &ug,
                          k2, p2, &ys, &us, zs);
        if (status != DG_OK) break;
        for (i = 0; i < @NAME@_NX; ++i) xs[i] = x[i] + h2r * k2[i];
        for (i = 0; i < r.n; ++i) ps[i] = xp[i] + h2 * p2[i];
        status = dg_deriv(&r, xs, ps, DG_YR(2 * j + 1), DG_Q(2 * j + 1), w[2 * j + 1], &ug,
                          k3, p3, &ys, &us, zs);
        if (status != DG_OK) break;
        for (i = 0; i < @NAME@_NX; ++i) xs[i] = x[i] + hr * k3[i];
        for (i = 0; i < r.n; ++i) ps[i] = xp[i] + h * p3[i];
        status = dg_deriv(&r, xs, ps, DG_YR(2 * j + 2), DG_Q(2 * j + 2), w[2 * j + 2], &ug,
                          k4, p4, &ys, &us, zs);
        if (status != DG_OK) break;
        for (i = 0; i < @NAME@_NX; ++i) x[i] += h6r * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
        for (i = 0; i < r.n; ++i) xp[i] += h6 * (p1[i] + 2 * p2[i] + 2 * p3[i] + p4[i]);
        for (i = 0; i < r.n_th; ++i) {
            dg_real lo = r.pv[r.i_tmin + i], hi = r.pv[r.i_tmax + i], *t = &x[r.i_th + i];
            *t = *t < lo ? lo : (*t > hi ? hi : *t);
        }
        ug = u;
    }
    info[0] = status; info[1] = nrec; info[2] = j;
    return status;
}

/* Sampled mode: y_j = C xp_j + D u_{j-1} + w_j; <name>_step_compensated (xc from zero; plain
 * <name>_step for a library without it) gives u_j and advances x by dt;
 * xp_{j+1} = Ad xp_j + Bd u_j.  z is taken from <name>_rhs at (x_j, y_j).  work: n doubles. */
int @name@_sim_sampled(const @name@_params *P, dg_real *x, double *xp, const double *plant,
                       const long *iopt, const double *dopt, const dg_real *yr,
                       const dg_real *q, const double *w, double *y_out, double *u_out,
                       double *z_out, double *th_out, double *x_out, long *info, double *work)
{
    dg_run r;
    dg_real xdot[@NAME@_NX], xs[@NAME@_NX], xc[@NAME@_NX], xcs[@NAME@_NX], z[@NAME@_NSTEPS], uu;
    double y = 0.0, u, u_prev;
    long j, i, nrec = 0;
    int status = DG_OK;

    dg_setup(&r, P, plant, iopt, dopt);
    u_prev = r.u_prev;
    for (i = 0; i < @NAME@_NX; ++i) xc[i] = 0;
    for (j = 0;; ++j) {
        if (!dg_state_ok(&r, x, xp)) { status = DG_DIVERGED; break; }
        y = dg_dot(r.c, xp, r.n) + r.d * u_prev + w[j];
        @name@_rhs(P, x, (dg_real)y, DG_YR(j), DG_Q(j), xdot, &uu, z);
        if (j < r.steps) {
            for (i = 0; i < @NAME@_NX; ++i) {
                xs[i] = x[i];
                xcs[i] = xc[i];
            }
#ifdef @NAME@_HAS_STEP_COMPENSATED
            @name@_step_compensated(P, xs, xcs, (dg_real)y, DG_YR(j), DG_Q(j), (dg_real)r.dt, &uu);
#else
            @name@_step(P, xs, (dg_real)y, DG_YR(j), DG_Q(j), (dg_real)r.dt, &uu);
#endif
        }
        u = (double)uu;
        if (!dg_finite_bounded(y, r.max_abs) || !dg_finite_bounded(u, r.max_abs)) {
            status = DG_DIVERGED;
            break;
        }
        if (j % r.rec == 0) dg_record(&r, nrec++, y, u, z, x, y_out, u_out, z_out, th_out, x_out);
        if (j == r.steps) break;
        for (i = 0; i < @NAME@_NX; ++i) {
            x[i] = xs[i];
            xc[i] = xcs[i];
        }
        for (i = 0; i < r.n; ++i) work[i] = dg_dot(r.a + i * r.n, xp, r.n) + r.b[i] * u;
        for (i = 0; i < r.n; ++i) xp[i] = work[i];
        u_prev = u;
    }
    info[0] = status; info[1] = nrec; info[2] = j;
    return status;
}

/* Sizes the harness was compiled against: sizeof(real), NX, NP, NYR, NQ, NSTEPS. */
void @name@_harness_info(long *out)
{
    out[0] = (long)sizeof(dg_real);
    out[1] = @NAME@_NX; out[2] = @NAME@_NP; out[3] = @NAME@_NYR;
    out[4] = @NAME@_NQ; out[5] = @NAME@_NSTEPS;
}
"""


def harness_source(name: str) -> str:
    """C text of the closed-loop harness for the controller ``<name>.h``.

    Compiled together with the controller, it adds ``<name>_sim_sampled``,
    ``<name>_sim_continuous`` and ``<name>_harness_info``; :class:`CController` uses them as a
    fast path, so a whole closed-loop run is one call into C.  It relies only on the contract's
    API and size macros; its real type is read from the ``<name>_law`` prototype with
    ``__typeof__`` (a GNU extension that gcc and clang accept in ``-std=c99 -pedantic``; the
    harness is a host-side tool, never firmware).
    """
    return _HARNESS.replace("@NAME@", name.upper()).replace("@name@", name)


# -- ctypes wrapper ---------------------------------------------------------------------------

_P = ctypes.c_void_p

#: Harness status codes (``HarnessRun.status``).
STATUS_OK, STATUS_DIVERGED, STATUS_LOOP = 0, 1, 2
STATUS_TEXT = {
    STATUS_OK: "completed",
    STATUS_DIVERGED: "diverged",
    STATUS_LOOP: "algebraic loop y = C x + D u(y) did not converge",
}


@dataclass(frozen=True)
class HarnessInput:
    """Numbers that fully describe one closed-loop run (the harness's interface).

    Built by :func:`darcgen.simulate.simulate`; the C harness and the Python loop of
    :mod:`darcgen.simulate` take exactly this, so the two engines cannot drift apart.

    Attributes
    ----------
    mode
        ``"sampled"`` or ``"continuous"``.
    P, x0
        Parameter vector and controller state at t = 0 (u-chain already initialised).
    xp0
        Plant state at t = 0.
    a, b, c, d
        Plant ``(Ad, Bd, C, D)`` discretised with ZOH at ``dt`` (sampled) or the continuous
        ``(A, B, C, D)`` (continuous); ``b`` and ``c`` are 1-D.
    dt, steps
        Sampling period or RK4 step, and the number of them (``steps + 1`` time points).
    yr, q, w
        Reference (NYR, npts), disturbance basis (NQ, npts) and output disturbance (npts,), at
        the sampling instants (``npts = steps + 1``) or on the RK4 half-step grid
        ``t_i = i dt / 2`` (``npts = 2 steps + 1``).
    u_prev
        Sampled: the input held before t = 0 (its feedthrough enters y_0).  Continuous: first
        guess of u for the k = 0 algebraic loop.
    max_abs
        Divergence threshold on |y| and |u|; every state must stay finite.
    record_every, record_x
        Decimation of the traces, and whether to keep the controller state trace.
    maxit
        Iteration limit of the algebraic-loop solver (continuous mode, k = 0, D != 0).
    """

    mode: str
    P: np.ndarray
    x0: np.ndarray
    xp0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: float
    dt: float
    steps: int
    yr: np.ndarray
    q: np.ndarray
    w: np.ndarray
    u_prev: float = 0.0
    max_abs: float = 1e12
    record_every: int = 1
    record_x: bool = False
    maxit: int = 50

    @property
    def npts(self) -> int:
        """Number of signal samples the mode needs."""
        return self.steps + 1 if self.mode == "sampled" else 2 * self.steps + 1


@dataclass
class HarnessRun:
    """Raw output of one run: traces with time as the last axis, truncated at a failure.

    ``status`` is one of ``STATUS_OK``, ``STATUS_DIVERGED``, ``STATUS_LOOP``; ``fail_step`` is
    the step (sample) index at which the run stopped (``steps`` when it completed).
    """

    status: int
    fail_step: int
    y: np.ndarray
    u: np.ndarray
    z: np.ndarray
    theta_hat: np.ndarray
    x: np.ndarray | None
    x_final: np.ndarray
    xp_final: np.ndarray

    @property
    def message(self) -> str:
        return STATUS_TEXT.get(self.status, f"status {self.status}")


def _ptr(a: np.ndarray | None) -> int | None:
    return None if a is None else a.ctypes.data


class CController:
    """A compiled ``<name>.h/.c`` controller with the methods of the design's NumPy module.

    Arguments keep the NumPy module's order ``(x, y, yr, q, P)`` (the C functions take ``P``
    first).  Arrays are converted to the build's real type (``float64``, or ``float32`` for a
    float build) only when they are not already contiguous arrays of it, so callers who keep
    their arrays in :attr:`dtype` pay no copies.  One plant at a time: no batch axis.

    Parameters
    ----------
    library
        Path to the shared library, or a loaded :class:`ctypes.CDLL`.
    shape
        The design's shape; checked against the compiled sizes when the harness is linked in.
    name
        The design's C name (the ``<name>_`` prefix).
    float_build
        The real type when the library has no harness to report it; default False (double).

    Raises
    ------
    CompilerError
        The library lacks the ``<name>_`` API, or its real type contradicts ``float_build``.
    ShapeError
        The compiled sizes differ from ``shape``.
    """

    def __init__(
        self,
        library: str | os.PathLike[str] | ctypes.CDLL,
        shape: Shape,
        name: str,
        *,
        float_build: bool | None = None,
    ) -> None:
        self.lib = library if isinstance(library, ctypes.CDLL) else ctypes.CDLL(str(library))
        self._shape = shape
        self.name = name
        try:
            self._rhs = getattr(self.lib, f"{name}_rhs")
            self._law = getattr(self.lib, f"{name}_law")
            self._init = getattr(self.lib, f"{name}_init_chain")
            self._step = getattr(self.lib, f"{name}_step")
        except AttributeError as exc:
            raise CompilerError(f"library {self.lib._name} lacks the {name}_* API: {exc}") from exc

        self._sim: dict[str, Any] = {}
        info = getattr(self.lib, f"{name}_harness_info", None)
        if info is not None:
            sizes = (ctypes.c_long * 6)()
            info.argtypes, info.restype = [_P], None
            info(sizes)
            real_size, *compiled = list(sizes)
            expected = [shape.nx, shape.np, shape.nyr, shape.nq, shape.nsteps]
            if compiled != expected:
                raise ShapeError(
                    f"{name} was compiled with NX, NP, NYR, NQ, NSTEPS = {tuple(compiled)}; "
                    f"shape {shape.tag} needs {tuple(expected)}"
                )
            if float_build is not None and float_build != (real_size == 4):
                raise CompilerError(
                    f"{name}: float_build={float_build} but the library's real type has "
                    f"{real_size} bytes"
                )
            float_build = real_size == 4
            for mode in ("sampled", "continuous"):
                fn = getattr(self.lib, f"{name}_sim_{mode}")
                fn.argtypes, fn.restype = [_P] * 16, ctypes.c_int
                self._sim[mode] = fn
        self.dtype = np.dtype(np.float32 if float_build else np.float64)
        real = ctypes.c_float if float_build else ctypes.c_double
        self._real = real
        self._rhs.argtypes, self._rhs.restype = [_P, _P, real, _P, _P, _P, _P, _P], None
        self._law.argtypes, self._law.restype = [_P, _P, real, _P, _P], real
        self._init.argtypes, self._init.restype = [_P, _P, real, _P, _P, _P], None
        self._step.argtypes, self._step.restype = [_P, _P, real, _P, _P, real, _P], None

    @classmethod
    def from_sources(
        cls,
        sources: Mapping[str, str] | Iterable[str | os.PathLike[str]],
        shape: Shape,
        name: str | None = None,
        *,
        cc: str | None = None,
        flags: Sequence[str] = DEFAULT_FLAGS,
        float_build: bool = False,
        harness: bool = True,
        cache: str | os.PathLike[str] | None = None,
    ) -> CController:
        """Compile (or fetch from the cache) a controller, plus the harness, and load it.

        Parameters
        ----------
        sources
            The design's ``<name>.h`` and ``<name>.c`` (see :func:`compile_shared`).
        shape
            The design's shape.
        name
            The C prefix; default: the stem of the single ``.h`` file among the sources.
        cc, flags, float_build, cache
            As for :func:`compile_shared`.
        harness
            Link in :func:`harness_source` (needed for the fast closed-loop runs).

        Raises
        ------
        CompilerError, ShapeError
            As for :func:`compile_shared` and :class:`CController`.
        """
        files = _read_sources(sources)
        if name is None:
            headers = [f for f in files if f.endswith(".h")]
            if len(headers) != 1:
                raise CompilerError(f"cannot infer the design name from sources {sorted(files)}")
            name = headers[0][:-2]
        if harness:
            files[f"{name}_harness.c"] = harness_source(name)
        path = compile_shared(files, name, cc=cc, flags=flags, float_build=float_build, cache=cache)
        return cls(path, shape, name, float_build=float_build)

    @property
    def shape(self) -> Shape:
        return self._shape

    @property
    def has_harness(self) -> bool:
        """True when the closed-loop harness is linked in (see :meth:`run_harness`)."""
        return bool(self._sim)

    # -- argument conversion ---------------------------------------------------------------------
    def _vec(self, a: ArrayLike, size: int, what: str) -> np.ndarray:
        arr = np.ascontiguousarray(a, dtype=self.dtype)
        if arr.shape != (size,):
            raise ParameterError(f"{what} has shape {arr.shape}; expected ({size},)")
        return arr

    def _args(
        self, x: ArrayLike, yr: ArrayLike, q: ArrayLike | None, P: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
        s = self._shape
        xv = self._vec(x, s.nx, "x")
        yrv = self._vec(yr, s.nyr, "yr")
        qv = self._vec(q, s.nq, "q") if s.nq else None
        pv = self._vec(P, s.np, "P")
        return xv, yrv, qv, pv

    # -- the contract's functions ----------------------------------------------------------------
    def rhs(
        self, x: ArrayLike, y: float, yr: ArrayLike, q: ArrayLike | None, P: ArrayLike
    ) -> tuple[np.ndarray, float, np.ndarray]:
        """``<name>_rhs``: (xdot, u, z) at one state."""
        xv, yrv, qv, pv = self._args(x, yr, q, P)
        xdot = np.empty(self._shape.nx, self.dtype)
        z = np.empty(self._shape.nsteps, self.dtype)
        u = self._real()
        self._rhs(
            pv.ctypes.data, xv.ctypes.data, y, yrv.ctypes.data, _ptr(qv),
            xdot.ctypes.data, ctypes.addressof(u), z.ctypes.data,
        )  # fmt: skip
        return xdot, float(u.value), z

    def law(
        self, x: ArrayLike, y: float, yr: ArrayLike, q: ArrayLike | None, P: ArrayLike
    ) -> float:
        """``<name>_law``: u^(k) without the projection."""
        xv, yrv, qv, pv = self._args(x, yr, q, P)
        return float(self._law(pv.ctypes.data, xv.ctypes.data, y, yrv.ctypes.data, _ptr(qv)))

    def init_chain(
        self, x: ArrayLike, y: float, yr: ArrayLike, q: ArrayLike | None, P: ArrayLike
    ) -> np.ndarray:
        """``<name>_init_chain``: a copy of x with the u-chain set so z_{rho+1..N} = 0."""
        xv, yrv, qv, pv = self._args(x, yr, q, P)
        out = np.empty(self._shape.nx, self.dtype)
        self._init(pv.ctypes.data, xv.ctypes.data, y, yrv.ctypes.data, _ptr(qv), out.ctypes.data)
        return out

    def step(
        self,
        x: ArrayLike,
        y: float,
        yr: ArrayLike,
        q: ArrayLike | None,
        P: ArrayLike,
        dt: float,
        out: np.ndarray | None = None,
    ) -> tuple[np.ndarray, float]:
        """``<name>_step``: (x after one sample, plant input for the coming interval).

        x is not modified; pass ``out`` (a contiguous array of :attr:`dtype`, which may be x
        itself) to advance in place without allocating.
        """
        xv, yrv, qv, pv = self._args(x, yr, q, P)
        if out is None:
            out = xv.copy()
        elif out is not xv:
            if out.dtype != self.dtype or out.shape != xv.shape or not out.flags.c_contiguous:
                raise ParameterError(
                    f"out must be a contiguous {self.dtype} array of shape {xv.shape}"
                )
            out[...] = xv
        u = self._real()
        self._step(
            pv.ctypes.data, out.ctypes.data, y, yrv.ctypes.data, _ptr(qv), dt,
            ctypes.addressof(u),
        )  # fmt: skip
        return out, float(u.value)

    # -- the harness fast path -------------------------------------------------------------------
    def run_harness(self, spec: HarnessInput) -> HarnessRun:
        """Run a whole closed loop in C (one call); the fast path of :mod:`darcgen.simulate`.

        Sampled mode: ``y_j = C xp_j + D u_{j-1} + w_j``; ``<name>_step`` gives ``u_j`` and
        advances x; ``xp_{j+1} = Ad xp_j + Bd u_j``.  Continuous mode: RK4 of plant and
        controller jointly, theta_hat clamped after each step.  See :class:`HarnessInput`.

        Raises
        ------
        CompilerError
            The library was loaded without the harness.
        ParameterError
            An input has the wrong size.
        """
        if spec.mode not in self._sim:
            raise CompilerError(f"{self.name}: no harness for mode {spec.mode!r} in the library")
        s = self._shape
        n = int(np.size(spec.b))
        plant = np.concatenate(
            [np.ravel(spec.a), np.ravel(spec.b), np.ravel(spec.c), [float(spec.d)]]
        ).astype(np.float64)
        if plant.size != n * n + 2 * n + 1:
            raise ParameterError(f"plant matrices do not fit a plant of order {n}")
        xp = np.array(spec.xp0, dtype=np.float64).reshape(n)  # a fresh array: advanced in place
        x = self._vec(spec.x0, s.nx, "x0").copy()
        pv = self._vec(spec.P, s.np, "P")
        npts = spec.npts
        yr = np.ascontiguousarray(np.asarray(spec.yr, dtype=self.dtype).T)
        q = np.ascontiguousarray(np.asarray(spec.q, dtype=self.dtype).T) if s.nq else None
        w = np.ascontiguousarray(spec.w, dtype=np.float64)
        for what, arr, want in (("yr", yr, (npts, s.nyr)), ("q", q, (npts, s.nq)),
                                ("w", w, (npts,))):  # fmt: skip
            if arr is not None and arr.shape != want:
                raise ParameterError(f"{what} samples have shape {arr.shape}; expected {want}")
        sl, psl = s.state_slices, s.param_slices
        rec = max(int(spec.record_every), 1)
        iopt = np.array(
            [
                n, spec.steps, rec, sl["theta_hat"].start, s.ntheta,
                sl["u_chain"].start if s.k else -1, int(spec.record_x),
                psl["theta_min"].start, psl["theta_max"].start, spec.maxit,
            ],
            dtype=np.dtype(ctypes.c_long),
        )  # fmt: skip
        tol = 64.0 * float(np.finfo(self.dtype).eps)
        dopt = np.array([spec.dt, spec.max_abs, spec.u_prev, tol], dtype=np.float64)
        nrec = spec.steps // rec + 1
        y_o, u_o = np.zeros(nrec), np.zeros(nrec)
        z_o, th_o = np.zeros((nrec, s.nsteps)), np.zeros((nrec, s.ntheta))
        x_o = np.zeros((nrec, s.nx)) if spec.record_x else None
        info = np.zeros(3, dtype=np.dtype(ctypes.c_long))
        work = np.zeros(5 * max(n, 1))
        self._sim[spec.mode](
            pv.ctypes.data, x.ctypes.data, xp.ctypes.data, plant.ctypes.data, iopt.ctypes.data,
            dopt.ctypes.data, yr.ctypes.data, _ptr(q), w.ctypes.data, y_o.ctypes.data,
            u_o.ctypes.data, z_o.ctypes.data, th_o.ctypes.data, _ptr(x_o), info.ctypes.data,
            work.ctypes.data,
        )  # fmt: skip
        status, k, j = (int(v) for v in info)
        return HarnessRun(
            status=status,
            fail_step=j,
            y=y_o[:k],
            u=u_o[:k],
            z=z_o[:k].T,
            theta_hat=th_o[:k].T,
            x=None if x_o is None else x_o[:k].T,
            x_final=x,
            xp_final=xp,
        )

"""A compiled controller driven from Python through ctypes, with the closed-loop C harness.

The generated C99 pair ``<name>.h/.c`` (contract.md) is the code that ships to firmware, so the
simulator exercises *that* code, not a Python imitation of it.  A small fixed C *harness*
(``templates/c99/harness.c.jinja``, :func:`harness_source`) runs a whole closed loop
(controller ``<name>_step`` or ``<name>_rhs`` against a linear plant) in C, because a Python
loop costs tens of microseconds per call while one controller sample costs well under one.
:class:`CController` wraps the loaded library with the methods of the design's NumPy module.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..discretization import DEFAULT_METHOD, check_method, step_discretization
from ..emit.core import render_template
from ..exceptions import CompilerError, ParameterError, ShapeError
from ..shape import Shape
from .compiler import DEFAULT_FLAGS, compile_shared, load_shared, read_sources
from .identifier import IdentifierRun

__all__ = [
    "CController",
    "HarnessInput",
    "HarnessRun",
    "harness_source",
]


def harness_source(name: str, identify: bool = False) -> str:
    """C text of the closed-loop harness for the controller ``<name>.h`` (with ``identify``,
    calling ``<name>_identify`` in sampled runs, method.md §23).

    Compiled together with the controller, it adds ``<name>_sim_sampled``,
    ``<name>_sim_continuous`` and ``<name>_harness_info``; :class:`CController` uses them as a
    fast path, so a whole closed-loop run is one call into C.  It relies only on the contract's
    API and size macros; its real type is read from the ``<name>_law`` prototype with
    ``__typeof__`` (a GNU extension that gcc and clang accept in ``-std=c99 -pedantic``; the
    harness is a host-side tool, never firmware).
    """
    return render_template("c99/harness.c.jinja", name=name, NAME=name.upper(),
                           identify=identify)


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

    Built by :func:`darcgen.simulation.simulate`; the C harness and the Python loop of
    :mod:`darcgen.simulation` take exactly this, so the two engines cannot drift apart.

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
    method
        Sampled mode: the controller's step, ``"exact"`` (``<name>_step``, the exact update of
        the linear states, method.md §11) or ``"rk4"`` (``<name>_step_rk4``).
    hold
        Sampled mode: the controller reads y, yr and q at every ``hold``-th step (the sample)
        and holds them over the steps between (multirate output: ``hold`` input updates per
        measurement, method.md §13.3); 1 reads them at every step.
    identifier
        Sampled mode: the output-error identifier and when it fits (method.md §23): the
        harness runs it when the library links ``<name>_identify``, the Python loop otherwise.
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
    method: str = DEFAULT_METHOD
    hold: int = 1
    identifier: IdentifierRun | None = None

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
    fits: int = 0  # identifier fits used (method.md §23)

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
        The library cannot be loaded, lacks the ``<name>_`` API, or its real type contradicts
        ``float_build``.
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
        if isinstance(library, ctypes.CDLL):
            self.lib = library
        else:
            try:
                self.lib = ctypes.CDLL(str(library))
            except OSError as exc:
                raise CompilerError(f"cannot load the library {library}: {exc}") from exc
        self._shape = shape
        self.name = name
        try:
            self._rhs = getattr(self.lib, f"{name}_rhs")
            self._law = getattr(self.lib, f"{name}_law")
            self._init = getattr(self.lib, f"{name}_init_chain")
            self._step = getattr(self.lib, f"{name}_step")
            self._prepare = getattr(self.lib, f"{name}_prepare")
            self._discrete_size = getattr(self.lib, f"{name}_discrete_size")
            self._step_rk4 = getattr(self.lib, f"{name}_step_rk4")
            self._check = getattr(self.lib, f"{name}_check_params")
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
            for mode, nargs in (("sampled", 21), ("continuous", 16)):
                fn = getattr(self.lib, f"{name}_sim_{mode}")
                fn.argtypes, fn.restype = [_P] * nargs, ctypes.c_int
                self._sim[mode] = fn
        #: Whether ``<name>_identify`` is linked in, so the harness runs the identifier.
        self.has_identifier = hasattr(self.lib, f"{name}_identify") and bool(self._sim)
        self.dtype = np.dtype(np.float32 if float_build else np.float64)
        real = ctypes.c_float if float_build else ctypes.c_double
        self._real = real
        self._rhs.argtypes, self._rhs.restype = [_P, _P, real, _P, _P, _P, _P, _P], None
        self._law.argtypes, self._law.restype = [_P, _P, real, _P, _P], real
        self._init.argtypes, self._init.restype = [_P, _P, real, _P, _P, _P], None
        self._step.argtypes, self._step.restype = [_P, _P, _P, real, _P, _P, _P], ctypes.c_int
        self._step_rk4.argtypes = [_P, _P, real, _P, _P, real, _P]
        self._step_rk4.restype = ctypes.c_int
        self._check.argtypes, self._check.restype = [_P], ctypes.c_int
        self._prepare.argtypes, self._prepare.restype = [_P, _P], None
        self._discrete_size.argtypes, self._discrete_size.restype = [], ctypes.c_int
        self._nd = int(self._discrete_size())
        #: The status code of the last :meth:`step` (0: taken; contract.md, "Status codes").
        self.step_status = 0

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
        identify: Mapping[str, str] | None = None,
    ) -> CController:
        """Compile (or fetch from the cache) a controller, plus the harness, and load it.

        Parameters
        ----------
        sources
            The design's ``<name>.h`` and ``<name>.c`` (see :func:`.compiler.compile_shared`).
        shape
            The design's shape.
        name
            The C prefix; default: the stem of the single ``.h`` file among the sources.
        cc, flags, float_build, cache
            As for :func:`.compiler.compile_shared`.
        harness
            Link in :func:`harness_source` (needed for the fast closed-loop runs).
        identify
            ``<name>_identify.h/.c`` (:func:`darcgen.emit.identify.identify_files`): linked in,
            with a harness that runs it (method.md §23).

        Raises
        ------
        CompilerError, ShapeError
            As for :func:`.compiler.compile_shared`, :func:`.compiler.load_shared` and
            :class:`CController`.
        """
        files = read_sources(sources)
        if name is None:
            headers = [f for f in files if f.endswith(".h")]
            if len(headers) != 1:
                raise CompilerError(f"cannot infer the design name from sources {sorted(files)}")
            name = headers[0][:-2]
        if identify is not None:
            files.update({f: t for f, t in identify.items() if f.endswith((".c", ".h"))})
        if harness:
            files[f"{name}_harness.c"] = harness_source(name, identify is not None)
        path = compile_shared(files, name, cc=cc, flags=flags, float_build=float_build, cache=cache)
        return cls(load_shared(path), shape, name, float_build=float_build)

    @property
    def shape(self) -> Shape:
        return self._shape

    @property
    def has_harness(self) -> bool:
        """True when the closed-loop harness is linked in (see :meth:`run_harness`)."""
        return bool(self._sim)

    def _identifier_arrays(
        self, spec: HarnessInput
    ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray | None]:
        """The sampled harness's identifier constants, options and work (none running: zero
        options)."""
        ident = spec.identifier
        opt = np.zeros(6, dtype=np.dtype(ctypes.c_long))
        if ident is None:
            return None, opt, None
        if not self.has_identifier:
            raise ParameterError(f"{self.name}: the library has no {self.name}_identify; build "
                                 "the controller with the case's identifier")  # fmt: skip
        opt[:] = [1, ident.first, ident.last, ident.every, ident.least, ident.iterations]
        const = np.ascontiguousarray(ident.constants, dtype=np.float64)
        work = np.concatenate([np.zeros(spec.steps // spec.hold + 1 + spec.steps + 1),
                               np.asarray(ident.start, dtype=np.float64),
                               np.zeros(self._shape.n + self._shape.m + 1)])  # fmt: skip
        return const, opt, work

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
        qv = self._vec(q, s.nq, "q") if s.nq and q is not None else None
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

    def check_params(self, P: ArrayLike) -> int:
        """``<name>_check_params``: 0 if the step functions can run with P, else the code of the
        first rule of certificates.validate that P breaks (contract.md, "Status codes")."""
        pv = self._vec(P, self._shape.np, "P")
        return int(self._check(pv.ctypes.data))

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
        *,
        method: str = DEFAULT_METHOD,
    ) -> tuple[np.ndarray, float]:
        """``<name>_step`` (method ``"exact"``, with the discretization of P at dt) or
        ``<name>_step_rk4``: (x after one sample, plant input for the coming interval).

        x is not modified; pass ``out`` (a contiguous array of :attr:`dtype`, which may be x
        itself) to advance in place without allocating. The C status lands in
        :attr:`step_status`; a refused sample returns x as it was and the held input.
        """
        check_method(method)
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
        signals = (y, yrv.ctypes.data, _ptr(qv))
        if method == "rk4":
            status = self._step_rk4(pv.ctypes.data, out.ctypes.data, *signals, dt,
                                    ctypes.addressof(u))  # fmt: skip
        else:
            dv = self._discrete(pv, dt)
            status = self._step(pv.ctypes.data, dv.ctypes.data, out.ctypes.data, *signals,
                                ctypes.addressof(u))  # fmt: skip
        self.step_status = status
        return out, float(u.value)

    def _discrete(self, P: np.ndarray, dt: float) -> np.ndarray:
        """D of P at dt in the build's real type (NaN where there is none: the step refuses),
        its block of constants filled by ``<name>_prepare`` (P in the build's real type)."""
        D = np.zeros(self._nd, dtype=self.dtype)
        matrices = step_discretization(self._shape, P, dt)
        D[: len(matrices)] = matrices
        pv = np.ascontiguousarray(P, dtype=self.dtype)
        self._prepare(pv.ctypes.data, D.ctypes.data)
        return D

    # -- the harness fast path -------------------------------------------------------------------
    def run_harness(self, spec: HarnessInput) -> HarnessRun:
        """Run a whole closed loop in C (one call); the fast path of :mod:`darcgen.simulation`.

        Sampled mode: ``y_j = C xp_j + D u_{j-1} + w_j``, read by the controller at every
        ``spec.hold``-th step and held in between; ``<name>_step_compensated`` (with the
        discretization of P at dt) or ``<name>_step_rk4_compensated`` (``spec.method``) gives
        ``u_j`` and advances x; ``xp_{j+1} = Ad xp_j + Bd u_j``.  Continuous mode: RK4 of plant and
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
                int(spec.method == "rk4"), spec.hold,
            ],
            dtype=np.dtype(ctypes.c_long),
        )  # fmt: skip
        tol = 64.0 * float(np.finfo(np.float32 if self.dtype == np.float32 else np.float64).eps)
        dopt = np.array([spec.dt, spec.max_abs, spec.u_prev, tol], dtype=np.float64)
        nrec = spec.steps // rec + 1
        y_o, u_o = np.zeros(nrec), np.zeros(nrec)
        z_o, th_o = np.zeros((nrec, s.nsteps)), np.zeros((nrec, s.ntheta))
        x_o = np.zeros((nrec, s.nx)) if spec.record_x else None
        info = np.zeros(3, dtype=np.dtype(ctypes.c_long))
        work = np.zeros(5 * max(n, 1))
        check_method(spec.method)
        head = [pv.ctypes.data]
        tail: list[int | None] = []
        fits = np.zeros(1, dtype=np.dtype(ctypes.c_long))
        if spec.mode == "sampled":
            dv = self._discrete(pv.astype(float), spec.dt)
            head.append(dv.ctypes.data)
            const, opt, id_work = self._identifier_arrays(spec)
            tail = [_ptr(const), opt.ctypes.data, _ptr(id_work), fits.ctypes.data]
        elif spec.identifier is not None:
            raise ParameterError("an identifier needs a sampled run")
        self._sim[spec.mode](
            *head, x.ctypes.data, xp.ctypes.data, plant.ctypes.data, iopt.ctypes.data,
            dopt.ctypes.data, yr.ctypes.data, _ptr(q), w.ctypes.data, y_o.ctypes.data,
            u_o.ctypes.data, z_o.ctypes.data, th_o.ctypes.data, _ptr(x_o), info.ctypes.data,
            work.ctypes.data, *tail,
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
            fits=int(fits[0]),
            x_final=x,
            xp_final=xp,
        )

"""The closed loop of Fig. 1 (and later Fig. 3) as ONE CasADi Function of one sample.

:class:`Loop` wires :mod:`toolbox.core.blocks` together; it holds no equations of its
own.  At sample k it

1. puts the exogenous signals at k (the reference window, theta_true(k), ...) into
   a namespace ``s``,
2. calls each block's ``output`` in the given order, adding its outputs to ``s``
   (so a block may read what earlier blocks produced),
3. calls every block's ``update`` with the complete ``s``.

The result is ``step(x, w, p) -> (x_next, out)`` with the packed state ``x``, the
exogenous column ``w`` at k, the design parameters ``p`` and the recorded signals
``out``.  :meth:`Loop.rolled` turns it into a horizon Function with ``mapaccum``,
so Python never loops over samples.  Both are cached by the blocks' *structure*,
so a new run with other numbers (theta rules, gains, coefficients) reuses them.

A structure's C library (the sample Function generated as C, with a driver over samples and runs) is built by
:mod:`toolbox.core.compiled`; :func:`compile_loops` keeps it with the structure's Functions and :func:`run_loops`
stacks the runs of one structure into one call of it.  Its public names are importable from here too.
"""

from __future__ import annotations

import threading
import warnings
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .. import config
from ..errors import ModelError
from . import cache
from .blocks import Block
from .cache import cache_dir
from .compiled import (
    CFLAGS,
    DRIVER_ABI,
    DRIVER_CFLAGS,
    CacheWarning,
    CompiledLoop,
    CompilerWarning,
    compile_drivers,
    compile_function,
    compiler,
)

__all__ = ["Loop", "RawRun", "clear_cache", "cache_info", "compile_function", "compile_loops", "run_loops",
           "run_packed", "CompiledLoop", "CompilerWarning", "CacheWarning", "cache_dir", "CHUNK", "BATCH_BYTES",
           "CFLAGS", "DRIVER_CFLAGS", "DRIVER_ABI"]

# structure key -> {"step": Function, N: rolled Function, ("compiled", N): compiled rolled Function}, least
# recently used first; at most config.defaults["loop_cache_size"] structures
_CACHE: OrderedDict[tuple, dict[Any, ca.Function]] = OrderedDict()
#: Samples per evaluation of the rolled Function (longer runs are chained, the state carried over).
#: mapaccum's build time grows faster than its length while evaluating costs the same per sample:
#: measured on Fig. 5(b) side by side, 1,000 against 10,000 builds the vpm+dob seek loop in 0.14 s
#: against 0.66 s (fixed+dob 0.10 s against 0.38 s) and runs 10,000 samples in the same 35 ms, with
#: bit-identical results; the paper study runs 3x faster.
CHUNK = 1_000
#: Bytes of stacked inputs and outputs per call of the driver (runs beyond it go in further calls).
BATCH_BYTES = 64 * 2**20


def compile_loops(loops: Sequence[Loop], jobs: int | None = None) -> list[CompiledLoop | None]:
    """The compiled library of each loop's structure (:class:`~toolbox.core.compiled.CompiledLoop`), compiling what
    is missing.

    Each structure is compiled once: kept in memory with the loop's other Functions and on disk
    (:func:`toolbox.core.compiled.compile_drivers`: under a SHA-256 of its C source, the CasADi version, the
    compiler and :data:`~toolbox.core.compiled.DRIVER_CFLAGS`, so a second process pays no compile, and loaded only
    if its bytes match the record of its build).  Missing libraries compile side by side on ``jobs`` threads
    (default: the CPU count).  Without a C compiler, or where compiling fails, the entry is None (the caller runs
    the VM) and one :class:`CompilerWarning` per reason is issued.  The bytes are read and hashed once per process
    and structure (the driver is then kept in memory).  A cache folder that is not this user's, or that others may
    write, is refused (:class:`toolbox.errors.CacheError`).
    """
    known = [_CACHE.get(lp.key, {}) for lp in loops]
    if all("driver" in entry for entry in known):   # every structure built before: nothing to look up
        return [entry["driver"] for entry in known]
    cc = compiler()
    if cc is None:
        return [None] * len(loops)
    directory = cache.ensure_dir()   # refused (CacheError) before anything in it is read
    cache.max_bytes()                # and a bad bound (CacheSettingError) before anything is compiled
    steps: dict[tuple, ca.Function] = {}
    for lp in loops:
        entry = _cached(lp.key)
        if "driver" not in entry and lp.key not in steps:
            steps[lp.key] = lp.step()
    for key, drv in compile_drivers(steps, cc, directory, jobs).items():
        _cached(key)["driver"] = drv
    return [_CACHE.get(lp.key, {}).get("driver") for lp in loops]


def run_loops(loops: Sequence[Loop], N: int | Sequence[int], x0s: Sequence[Mapping[str, Any] | None] | None = None,
              compiled: bool | None = None) -> list[RawRun]:
    """Run many loops (``N``: the samples of each, or one number for all); equal structures share a call.

    The same results as ``[lp.run(n, x0, compiled) for lp, n, x0 in zip(loops, N, x0s)]``, bit for bit:
    the runs of one structure and length are stacked (at most :data:`BATCH_BYTES` a call) and the compiled
    driver loops over them; every missing structure compiles first, side by side (:func:`compile_loops`).
    On the VM (no compiler, or ``compiled = False``) each runs alone.
    """
    Ns = [int(N)] * len(loops) if isinstance(N, (int, np.integer)) else [int(n) for n in N]
    x0s = list(x0s) if x0s is not None else [None] * len(loops)
    if not len(x0s) == len(Ns) == len(loops):
        raise ValueError(f"run_loops: {len(loops)} loops, {len(Ns)} lengths and {len(x0s)} initial states")
    use_c = config.compiled_default() if compiled is None else compiled
    drivers = compile_loops(loops) if use_c else [None] * len(loops)
    out: list[RawRun | None] = [None] * len(loops)
    groups: dict[tuple, list[int]] = {}
    for i, (lp, drv) in enumerate(zip(loops, drivers)):
        if drv is None:
            out[i] = lp._run_vm(Ns[i], x0s[i])
        else:
            groups.setdefault((lp.key, Ns[i]), []).append(i)
    for (_, n), idx in groups.items():
        drv = drivers[idx[0]]
        step = max(1, BATCH_BYTES // max(1, 8 * n * (drv.nw + drv.nx + drv.nrec)))
        for start in range(0, len(idx), step):
            part = idx[start:start + step]
            for i, raw in zip(part, _run_compiled(drv, [loops[i] for i in part], n, [x0s[i] for i in part])):
                out[i] = raw
    return out  # type: ignore[return-value]


def run_packed(loop: Loop, W: np.ndarray, p: np.ndarray, x0: np.ndarray, compiled: bool | None = None, *,
               X: np.ndarray | None = None, OUT: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """R runs of one structure from inputs already packed: ``W`` (R, N, nw), ``p`` (R, np), ``x0`` (R, nx), all
    float64; returns the states (R, N + 1, nx), row 0 of each run its x(0), and the recorded signals (R, N, nrec)
    in ``loop.record``'s order (into ``X`` and ``OUT`` where given: C-contiguous float64 of those shapes).

    What :func:`run_loops` does once each run's blocks have packed their numbers, for a caller that packs them
    itself (:mod:`toolbox.run.batch`: runs that differ only in numbers).  The compiled driver runs them in one
    call (at most :data:`BATCH_BYTES` of inputs and outputs a call); on the VM (no compiler, or ``compiled =
    False``) each runs as :meth:`Loop.run` would.  The numbers equal :meth:`Loop.run`'s on the same inputs, bit
    for bit, either way.
    """
    R, N = W.shape[0], W.shape[1]
    nrec = len(loop.record)
    use_c = config.compiled_default() if compiled is None else compiled
    drv = compile_loops([loop])[0] if use_c else None
    X = np.empty((R, N + 1, loop.nx)) if X is None else X
    OUT = np.empty((R, N, nrec)) if OUT is None else OUT
    if X.shape != (R, N + 1, loop.nx) or OUT.shape != (R, N, nrec):
        raise ValueError(f"run_packed: X {X.shape} and OUT {OUT.shape}; expected {(R, N + 1, loop.nx)} and "
                         f"{(R, N, nrec)}")
    X[:, 0] = x0
    if drv is None:
        for r in range(R):
            OUT[r], _ = loop._vm_chunk(N, X[r, 0], np.ascontiguousarray(W[r]), np.ascontiguousarray(p[r]), X[r, 1:])
        return X, OUT
    W = np.ascontiguousarray(W, dtype=float)
    p = np.ascontiguousarray(p, dtype=float)
    step = max(1, BATCH_BYTES // max(1, 8 * N * (drv.nw + drv.nx + drv.nrec)))
    for start in range(0, R, step):
        sl = slice(start, min(R, start + step))
        if start == 0 and sl.stop == R:
            drv(W, p, X, OUT)
        else:
            Xs, Os = np.ascontiguousarray(X[sl]), np.empty((sl.stop - sl.start, N, nrec))
            drv(np.ascontiguousarray(W[sl]), np.ascontiguousarray(p[sl]), Xs, Os)
            X[sl], OUT[sl] = Xs, Os
    return X, OUT


_SCRATCH = threading.local()


def _scratch(shape: tuple[int, ...]) -> np.ndarray:
    """A float64 buffer of ``shape`` kept per thread (first-touching fresh memory for every batch of inputs cost
    as much as the closed-form loop itself: 0.5 ms a 10,000-sample run)."""
    need = int(np.prod(shape))
    buf = getattr(_SCRATCH, "buf", None)
    if buf is None or buf.size < need:
        buf = _SCRATCH.buf = np.empty(max(need, 1))
    return buf[:need].reshape(shape)


def _run_compiled(drv: CompiledLoop, loops: Sequence[Loop], N: int,
                  x0s: Sequence[Mapping[str, Any] | None]) -> list[RawRun]:
    R = len(loops)
    W = _scratch((R, N, drv.nw))   # inputs only: no result points into them, so one buffer serves every call
    p = np.empty((R, drv.np))
    X = np.empty((R, N + 1, drv.nx))
    for r, (lp, x0_r) in enumerate(zip(loops, x0s)):
        X[r, 0] = lp.pack_x0(x0_r)
        lp.pack_signals(N, out=W[r])
        p[r] = lp.pack_params()
    OUT = np.empty((R, N, drv.nrec))
    drv(W, p, X, OUT)
    return [RawRun({name: OUT[r, :, i] for i, name in enumerate(lp.record)}, X[r], lp.state_index)
            for r, lp in enumerate(loops)]



def clear_cache() -> None:
    """Forget every built sample and horizon Function."""
    _CACHE.clear()


def cache_info() -> dict[str, int]:
    """How many loop structures are built, and the bound (``toolbox.config.defaults["loop_cache_size"]``)."""
    return {"structures": len(_CACHE), "max_structures": int(config.defaults["loop_cache_size"])}


def _cached(key: tuple) -> dict[Any, ca.Function]:
    """The cache entry of a loop structure, made most recent; the least recent go beyond the bound."""
    entry = _CACHE.setdefault(key, {})
    _CACHE.move_to_end(key)
    while len(_CACHE) > max(1, int(config.defaults["loop_cache_size"])):
        _CACHE.popitem(last=False)
    return entry


def __getattr__(name: str):
    if name == "DEFAULT_COMPILED":  # the earlier import-time global: now toolbox.config
        warnings.warn("toolbox.core.loop.DEFAULT_COMPILED is replaced by toolbox.config.defaults['compiled']",
                      DeprecationWarning, stacklevel=2)
        return config.compiled_default()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _index(entries: Sequence[tuple[str, int]]) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in entries:
        out[name] = slice(start, start + size)
        start += size
    return out


@dataclass(frozen=True)
class RawRun:
    """What one rolled run returns: recorded signals (name -> (N,)) and the state trajectory (N+1, nx)."""

    signals: dict[str, np.ndarray]
    states: np.ndarray
    state_index: dict[str, slice]

    def state(self, name: str) -> np.ndarray:
        """The trajectory of one named state, shape (N + 1, size), row 0 being x(0)."""
        if name not in self.state_index:
            raise KeyError(f"unknown state {name!r}; known: {', '.join(self.state_index)}")
        return self.states[:, self.state_index[name]]


@dataclass(frozen=True)
class Loop:
    """A set of blocks evaluated in order, and the signals to record (scalars)."""

    blocks: tuple[Block, ...]
    record: tuple[str, ...]
    _meta: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = [b.name for b in self.blocks]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ModelError(f"loop: block names must be unique, repeated: {sorted(dup)}")
        exo: dict[str, int] = {}
        for b in self.blocks:
            for k, n in b.exogenous().items():
                if k in exo:
                    raise ModelError(f"loop: exogenous signal {k!r} provided by two blocks")
                exo[k] = n
        self._meta["exo"] = tuple(exo.items())
        self._meta["states"] = tuple((f"{b.name}.{k}", n) for b in self.blocks for k, n in b.state_layout())
        self._meta["params"] = tuple(
            (f"{b.name}.{k}", int(np.size(v))) for b in self.blocks for k, v in b.params().items()
        )

    # -- registries ----------------------------------------------------------------
    @property
    def state_index(self) -> dict[str, slice]:
        return _index(self._meta["states"])

    @property
    def param_index(self) -> dict[str, slice]:
        return _index(self._meta["params"])

    @property
    def exo_index(self) -> dict[str, slice]:
        return _index(self._meta["exo"])

    @property
    def nx(self) -> int:
        return sum(n for _, n in self._meta["states"])

    @property
    def key(self) -> tuple:
        return (tuple(b.structure() for b in self.blocks), self.record,
                self._meta["states"], self._meta["params"], self._meta["exo"])

    # -- symbolic build --------------------------------------------------------------
    def _build(self) -> ca.Function:
        nx = self.nx
        nw = sum(n for _, n in self._meta["exo"])
        npar = sum(n for _, n in self._meta["params"])
        x, w, p = ca.SX.sym("x", nx), ca.SX.sym("w", nw), ca.SX.sym("p", npar)
        sidx, pidx = self.state_index, self.param_index
        s: dict[str, Any] = {k: w[sl] for k, sl in self.exo_index.items()}

        def views(b: Block):
            xs = {k: x[sidx[f"{b.name}.{k}"]] for k, _ in b.state_layout()}
            ps = {k: p[pidx[f"{b.name}.{k}"]] for k in b.params()}
            return xs, ps

        for b in self.blocks:
            xs, ps = views(b)
            try:
                out = b.output(xs, s, ps)
            except KeyError as exc:
                raise ModelError(f"loop: block {b.name!r} reads signal {exc.args[0]!r}, "
                                 "which no earlier block provides") from None
            for k in out:
                if k in s:
                    raise ModelError(f"loop: signal {k!r} of block {b.name!r} is already defined")
            s.update({k: ca.SX(v) if not isinstance(v, ca.SX) else v for k, v in out.items()})
        x_next = []
        for b in self.blocks:
            xs, ps = views(b)
            try:
                upd = b.update(xs, s, ps)
            except KeyError as exc:
                raise ModelError(f"loop: block {b.name!r} updates from unknown signal {exc.args[0]!r}") from None
            for k, n in b.state_layout():
                v = upd[k]
                if v.numel() != n:
                    raise ModelError(f"loop: state {b.name}.{k} has size {n}, update gives {v.numel()}")
                x_next.append(v)
        missing = [r for r in self.record if r not in s]
        if missing:
            raise ModelError(f"loop: cannot record unknown signals {missing}; known: {sorted(s)}")
        for r in self.record:
            if s[r].numel() != 1:
                raise ModelError(f"loop: recorded signal {r!r} must be a scalar, has {s[r].numel()} entries")
        out = ca.vertcat(*[s[r] for r in self.record])
        xn = ca.vertcat(*x_next) if x_next else ca.SX(0, 1)
        return ca.Function("loop_step", [x, w, p], [xn, out], ["x", "w", "p"], ["x_next", "out"])

    def step(self) -> ca.Function:
        """The sample Function ``(x, w, p) -> (x_next, out)``, built once per structure."""
        entry = _cached(self.key)
        if "step" not in entry:
            entry["step"] = self._build()
        return entry["step"]

    def rolled(self, N: int, compiled: bool = False) -> ca.Function:
        """``(x0, W[nw x N], p) -> (X[nx x N], OUT[nrec x N])``; column k of X is x(k+1).

        ``mapaccum`` rolls the sample Function over the horizon; ``p`` is one column,
        the same at every sample.  ``compiled``: the same Function as generated C
        (:func:`compile_function`), identical results.
        """
        entry = _cached(self.key)
        if compiled:
            if ("compiled", N) not in entry:
                entry[("compiled", N)] = compile_function(self.rolled(N))
            return entry[("compiled", N)]
        if N not in entry:
            F = self.step()
            acc = F.mapaccum("loop_acc", N)
            x0, W, p = ca.MX.sym("x0", F.size1_in(0)), ca.MX.sym("W", F.size1_in(1), N), ca.MX.sym("p", F.size1_in(2))
            X, OUT = acc(x0, W, ca.repmat(p, 1, N))
            entry[N] = ca.Function("loop", [x0, W, p], [X, OUT], ["x0", "W", "p"], ["X", "OUT"])
        return entry[N]

    # -- numbers -----------------------------------------------------------------------
    def pack_params(self) -> np.ndarray:
        parts = [np.atleast_1d(np.asarray(v, float)).ravel() for b in self.blocks for v in b.params().values()]
        return np.concatenate(parts) if parts else np.zeros(0)

    def pack_x0(self, overrides: Mapping[str, Any] | None = None) -> np.ndarray:
        """Initial state; ``overrides`` maps ``"block.state"`` names to values."""
        x0 = np.concatenate([np.atleast_1d(np.asarray(b.x0()[k], float)) for b in self.blocks
                             for k, _ in b.state_layout()] or [np.zeros(0)])
        idx = self.state_index
        for name, val in (overrides or {}).items():
            if name not in idx:
                raise KeyError(f"unknown state {name!r}; known: {', '.join(idx)}")
            v = np.atleast_1d(np.asarray(val, float))
            if v.size != idx[name].stop - idx[name].start:
                raise ValueError(f"state {name!r}: expected {idx[name].stop - idx[name].start} values, got {v.size}")
            x0[idx[name]] = v
        return x0

    def pack_signals(self, N: int, out: np.ndarray | None = None) -> np.ndarray:
        """The exogenous inputs, shape (nw, N), stored column-major (sample by sample) as CasADi reads them.

        ``out``: an (N, nw) C-contiguous array to fill instead of a new one (every entry is written)."""
        idx = self.exo_index
        nw = sum(n for _, n in self._meta["exo"])
        if out is None:
            W = np.empty((N, nw))
        elif out.shape != (N, nw) or not out.flags.c_contiguous:
            raise ValueError(f"pack_signals: out has shape {out.shape}; expected C-contiguous ({N}, {nw})")
        else:
            W = out
        filled = 0
        for b in self.blocks:
            for k, v in b.signals(N).items():
                W[:, idx[k]] = np.asarray(v, float).T
                filled += idx[k].stop - idx[k].start
        if filled != nw:
            raise ModelError(f"loop: the blocks' signals fill {filled} of the {nw} exogenous entries")
        return W.T

    def run(self, N: int, x0: Mapping[str, Any] | None = None, compiled: bool | None = None) -> RawRun:
        """Roll the loop over N samples and return the recorded signals and the states.

        ``compiled`` (default: :func:`toolbox.config.compiled_default`, on where a C compiler is found):
        the structure's C library (:func:`compile_loops`: the generated sample Function driven by a C
        loop over the samples); else the CasADi VM (:meth:`rolled`).  Both give the same numbers.
        """
        use_c = config.compiled_default() if compiled is None else compiled
        drv = compile_loops([self])[0] if use_c else None
        if drv is None:
            return self._run_vm(N, x0)
        return _run_compiled(drv, [self], N, [x0])[0]

    def run_stream(self, N: int, directory: str | Path, chunk: int = 100_000, x0: Mapping[str, Any] | None = None,
                   compiled: bool | None = None) -> tuple[dict[str, np.ndarray], np.ndarray, bool]:
        """Roll the loop over N samples ``chunk`` at a time, appending every recorded signal to
        ``directory/<name>.npy`` as it goes, so that no trajectory of N samples is held in memory: only the
        exogenous inputs the blocks hold, one chunk of inputs and outputs, and the state.

        Returns the signals (read-only memory maps of the files), x(N) and whether every value was finite.  Each
        chunk starts from the state the last one ended in, so the numbers equal :meth:`run`'s bit for bit
        (tests/test_memory.py).
        """
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
            raise ValueError(f"run_stream: chunk = {chunk!r}; expected an integer >= 1")
        use_c = config.compiled_default() if compiled is None else compiled
        drv = compile_loops([self])[0] if use_c else None
        idx = self.exo_index
        full = {k: np.asarray(v, float) for b in self.blocks for k, v in b.signals(N).items()}   # (size, N) each
        nw, nrec = sum(n for _, n in self._meta["exo"]), len(self.record)
        # plain appends behind a .npy header, not a writable memory map: written pages of a map stay resident
        # (they count in the RSS) until the kernel writes them back, which would hold the trajectory after all
        files = {}
        for r in self.record:
            fh = open(directory / f"{r}.npy", "wb")
            np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (N,)})
            files[r] = fh
        x_k = self.pack_x0(x0)
        p = self.pack_params()
        finite = True
        for start in range(0, N, chunk):
            n = min(chunk, N - start)
            W = np.empty((n, nw))
            for k, v in full.items():
                W[:, idx[k]] = v[:, start:start + n].T
            if drv is not None:
                X = np.empty((1, n + 1, self.nx))
                X[0, 0] = x_k
                OUT = np.empty((1, n, nrec))
                drv(W[None], p[None], X, OUT)
                out, x_k = OUT[0], X[0, -1].copy()
            else:
                out, x_k = self._vm_chunk(n, x_k, W, p)
            finite = finite and bool(np.isfinite(out).all())   # checked here: reading the files back would map them
            for i, r in enumerate(self.record):
                files[r].write(np.ascontiguousarray(out[:, i], dtype="<f8").tobytes())
        for f in files.values():
            f.close()
        signals = {r: np.load(directory / f"{r}.npy", mmap_mode="r") for r in self.record}
        return signals, x_k, finite

    def _vm_chunk(self, n: int, x_k: np.ndarray, W: np.ndarray, p: np.ndarray, X: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """n samples on the VM from x_k: (OUT (n, nrec), x(n)); the states x(1..n) go to ``X`` (n, nx) if given.

        Evaluated through a ``FunctionBuffer`` on numpy memory (no conversion to and from ``DM``, which costs as
        much as the loop), in pieces of CHUNK samples with the state carried across: building a mapaccum of 10^5
        samples takes ~10 s, evaluating it 0.3 s, so one chunk Function serves any length (plus the remainder)."""
        OUT = np.empty((n, len(self.record)))
        X = np.empty((n, self.nx)) if X is None else X
        for s in range(0, n, CHUNK):
            m = min(CHUNK, n - s)
            buf, evaluate = self.rolled(m).buffer()
            args = (np.ascontiguousarray(x_k), np.ascontiguousarray(W[s:s + m]), p)  # alive until evaluate()
            results = (X[s:s + m], OUT[s:s + m])
            for i, a in enumerate(args):
                if a.size:
                    buf.set_arg(i, memoryview(a))
            for i, a in enumerate(results):
                if a.size:
                    buf.set_res(i, memoryview(a))
            evaluate()
            x_k = X[s + m - 1].copy() if self.nx else x_k
        return OUT, x_k

    def _run_vm(self, N: int, x0: Mapping[str, Any] | None = None) -> RawRun:
        """The rolled Function on the CasADi VM (:meth:`_vm_chunk` over the whole run)."""
        x_init = self.pack_x0(x0)
        W = np.ascontiguousarray(self.pack_signals(N).T)   # (N, nw): column-major (nw, N)
        X = np.empty((N, self.nx))                          # column-major (nx, N)
        OUT, _ = self._vm_chunk(N, x_init, W, self.pack_params(), X)
        states = np.vstack([x_init[None, :], X])
        return RawRun({r: OUT[:, i] for i, r in enumerate(self.record)}, states, self.state_index)

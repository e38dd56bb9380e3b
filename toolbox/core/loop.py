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
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import warnings
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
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

__all__ = ["Loop", "RawRun", "clear_cache", "cache_info", "compile_function", "compile_loops", "run_loops",
           "CompiledLoop", "CompilerWarning", "CacheWarning", "cache_dir"]

# structure key -> {"step": Function, N: rolled Function, ("compiled", N): compiled rolled Function}, least
# recently used first; at most config.defaults["loop_cache_size"] structures
_CACHE: OrderedDict[tuple, dict[Any, ca.Function]] = OrderedDict()
#: Samples per evaluation of the rolled Function (longer runs are chained, the state carried over).
#: mapaccum's build time grows faster than its length while evaluating costs the same per sample:
#: measured on Fig. 5(b) side by side, 1,000 against 10,000 builds the vpm+dob seek loop in 0.14 s
#: against 0.66 s (fixed+dob 0.10 s against 0.38 s) and runs 10,000 samples in the same 35 ms, with
#: bit-identical results; the paper study runs 3x faster.
CHUNK = 1_000
#: Flags of the system C compiler for the generated loop (part of the cache key).
#: ``-ffp-contract=off``: no fused multiply-adds, so the compiled loop rounds as the VM does on every CPU.
CFLAGS = ("-O2", "-ffp-contract=off", "-fPIC", "-shared")
_WARNED: set[str] = set()


class CompilerWarning(UserWarning):
    """No C compiler (or the compile failed): the CasADi virtual machine runs instead."""


class CacheWarning(CompilerWarning):
    """A library in the cache did not match the record of its build (cut, foreign, swapped, unrecorded): it was
    compiled again instead of loaded (:mod:`toolbox.core.cache`)."""


def _warn_rejected(reasons: Sequence[str]) -> None:
    for reason in reasons:
        warnings.warn(f"compiled-loop cache: {reason}; compiled it again instead of loading it", CacheWarning,
                      stacklevel=4)


def _checked(path: Path) -> tuple[cache.Image | None, str | None]:
    """The checked bytes of the cached library ``path`` (:func:`toolbox.core.cache.read`), else None and why not (None
    when there is simply no library yet)."""
    try:
        return cache.read(path), None
    except FileNotFoundError:
        return None, None
    except cache.RejectedLibrary as exc:
        return None, str(exc)
    except OSError as exc:   # unreadable (a folder under the name, ...): rebuilt like a foreign file
        return None, f"{path}: unreadable ({exc.strerror or exc})"


#: The script that runs each compiler in a process group of its own, killed with its starter (see
#: :func:`_run_compiler`).
_GUARD = str(Path(__file__).with_name("_ccguard.py"))


def _run_compiler(cmd: Sequence[str]) -> subprocess.CompletedProcess:
    """Run the compiler command ``cmd``; it and its children (``cc1``, ``as``, ``ld``) end with this process.

    Not ``preexec_fn=procs.die_with_parent``: :func:`compile_loops` starts compilers from a thread pool (and
    callers may run threads of their own), and a ``preexec_fn`` runs Python in the forked child of a threaded
    process, where any lock another thread held at the fork (an import lock, an I/O or logging lock, the C
    library's allocator or dynamic loader, which the ``ctypes.CDLL`` in ``die_with_parent`` enters) stays
    held: the child can hang before ``exec``, as :mod:`subprocess`' documentation warns.  And a death signal
    on the compiler driver alone would leave the ``cc1`` it started running.  Instead a tiny standard-library
    script (``_ccguard.py``: 30 ms more than a bare spawn, measured; a compile takes 0.5 s or more) runs in a
    new session, so in a process group of its own, asks for SIGTERM when its starter dies
    (``PR_SET_PDEATHSIG``; the starter is this thread, which waits for it, so the signal comes when the
    process dies), and then kills the group.  If this process is interrupted itself (KeyboardInterrupt) it
    kills the group here.  Without POSIX process groups (Windows), or without an
    interpreter to start, the compiler runs directly."""
    if os.name != "posix" or not sys.executable:   # (no interpreter to start: an embedded Python)
        return subprocess.run(list(cmd), capture_output=True, text=True)
    proc = subprocess.Popen([sys.executable, "-I", "-S", _GUARD, str(os.getpid()), *cmd], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate()
    except BaseException:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
        raise
    return subprocess.CompletedProcess(list(cmd), proc.returncode, out, err)


def _compiler() -> str | None:
    """``$CC`` if it is on the PATH, else the first of cc, gcc, clang that is (looked up once per CC and PATH)."""
    return _find_compiler(os.environ.get("CC"), os.environ.get("PATH"))


@functools.lru_cache(maxsize=8)
def _find_compiler(cc: str | None, path: str | None) -> str | None:
    if cc and shutil.which(cc, path=path):
        return cc
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name, path=path):
            return name
    return None


def compile_function(fn: ca.Function) -> ca.Function:
    """``fn`` generated as C, compiled with the system compiler and loaded with ``casadi.external``.

    The shared library is cached on disk (:mod:`toolbox.core.cache`) under a SHA-256 of the generated source, the
    CasADi version and the flags, so a second run (in any process) pays no compile.  What is loaded is the
    bytes checked against the record of the library's build, from memory (:func:`toolbox.core.cache.load`); a
    library that does not match is compiled again, with a :class:`CacheWarning`.  Without a compiler, or if
    compiling fails, ``fn`` itself (the virtual machine) is returned, with one :class:`CompilerWarning` per
    reason.  A cache folder that is not this user's, or that others may write, is refused
    (:class:`toolbox.errors.CacheError`).
    """
    cc = _compiler()
    if cc is None:
        if "none" not in _WARNED:
            _WARNED.add("none")
            warnings.warn("no C compiler found (set CC, or install cc/gcc/clang): running the CasADi VM instead",
                          CompilerWarning, stacklevel=3)
        return fn
    directory = cache.ensure_dir()
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(fn.name() + ".c", {"with_header": False})
        cg.add(fn)
        src_path = Path(cg.generate(tmp + os.sep))
        src = src_path.read_bytes()
        tail = f"{ca.__version__}record-{cache.RECORD_FORMAT}{' '.join((cc, *CFLAGS))}"
        key = hashlib.sha256(src + tail.encode()).hexdigest()[:24]
        target = directory / f"{fn.name()}_{key}.so"
        image, _ = _checked(target)
        built = False
        if image is None:
            with cache.locked([target]):
                image, reason = _checked(target)   # another process may have built it meanwhile
                if image is None:
                    built = True
                    _warn_rejected([reason] if reason else [])
                    partial = target.with_name(f"{target.stem}.{os.getpid()}.{threading.get_ident()}.cc.tmp")
                    try:
                        proc = _run_compiler([cc, *CFLAGS, str(src_path), "-o", str(partial), "-lm"])
                        if proc.returncode != 0:
                            if "fail" not in _WARNED:
                                _WARNED.add("fail")
                                warnings.warn(f"compiling the loop with {cc} failed ({proc.stderr.strip()[:200]}): "
                                              "running the CasADi VM instead", CompilerWarning, stacklevel=3)
                            return fn
                        image = cache.store(partial, [target], " ".join((cc, *CFLAGS)))[target]
                    finally:
                        partial.unlink(missing_ok=True)
        if built:
            cache.prune()
    out = cache.load(image, lambda path: ca.external(fn.name(), path))
    cache.touch(target)
    return out


#: Flags of the system C compiler for the loop's driver library (part of its cache key).  ``-O1``: chosen
#: by measurement (benchmarks/bench_suite.py, "compile level"): against -O2 it compiles the paper's
#: structures in about 0.7x the time and runs them in about 1.3x, which the main job (a few runs per
#: structure) and a sweep (hundreds) both come out ahead on; -O0 compiles little faster but runs 2x slower.
#: ``-ffp-contract=off`` as :data:`CFLAGS`: the driver rounds as the VM does (identical here, bit for bit).
DRIVER_CFLAGS = ("-O1", "-ffp-contract=off", "-fPIC", "-shared")

# The driver: R runs of N samples each, back to back, each sample one call of the generated sample
# Function; x(k) is read from the column the previous sample wrote.  Written once per structure
# beside CasADi's own C of the sample Function; ctypes calls it without the GIL.
_DRIVER_C = r"""
#include <stdlib.h>
/* X holds R trajectories of N + 1 states each: row 0 of a run is x(0) (the caller's), row k + 1 is x(k + 1) */
CASADI_SYMBOL_EXPORT int vpmff_run(long long R, long long N, const casadi_real* W, const casadi_real* p,
                                   casadi_real* X, casadi_real* OUT) {
  const casadi_real* arg[%(sz_arg)d];
  casadi_real* res[%(sz_res)d];
  casadi_int iw[%(sz_iw)d];
  casadi_real* w = (casadi_real*)malloc(sizeof(casadi_real) * %(sz_w)d);
  long long r, k;
  if (!w) return -1;
  for (r = 0; r < R; ++r) {
    const casadi_real* Wr = W + r * N * %(nw)d;
    const casadi_real* pr = p + r * %(np)d;
    casadi_real* Xr = X + r * (N + 1) * %(nx)d;
    casadi_real* Or = OUT + r * N * %(nrec)d;
    for (k = 0; k < N; ++k) {
      arg[0] = Xr + k * %(nx)d;
      arg[1] = Wr + k * %(nw)d;
      arg[2] = pr;
      res[0] = Xr + (k + 1) * %(nx)d;
      res[1] = Or + k * %(nrec)d;
      if (loop_step(arg, res, iw, w, 0)) { free(w); return (int)(r + 1); }
    }
  }
  free(w);
  return 0;
}
"""
#: Bytes of stacked inputs and outputs per call of the driver (runs beyond it go in further calls).
BATCH_BYTES = 64 * 2**20


# SHA-256 -> the library loaded from those bytes: the structures of one batch compile share one library (hard
# links), which is then mapped once, not once per structure
_LIBS: dict[str, ctypes.CDLL] = {}
_LIBS_LOCK = threading.Lock()


class CompiledLoop:
    """One loop structure as a C library: the generated sample Function and a driver over samples and runs.

    ``self(W, p, X, OUT)`` runs R runs of N samples in one call: ``W`` (R, N, nw) and ``p`` (R, np) in,
    ``X`` (R, N + 1, nx) with x(0) in row 0 of each run, ``OUT`` (R, N, nrec) out, all C-contiguous
    float64; the driver writes x(k + 1) into row k + 1 (so the trajectory needs no copy).  The call
    releases the GIL (ctypes), so threads can run structures side by side.

    Parameters
    ----------
    path : Path
        The library in the cache (:mod:`toolbox.core.cache`).
    sizes : tuple of int
        nx, nw, np and nrec of the sample Function.
    symbol : str
        The driver's name in the library.
    image : toolbox.core.cache.Image, optional
        The library's bytes, already checked against its record (as :func:`compile_loops` has them); else
        they are read from ``path`` and checked here (:func:`toolbox.core.cache.read`, which raises
        :class:`toolbox.core.cache.RejectedLibrary` if they do not match).  Either way the checked bytes are what
        is loaded (:func:`toolbox.core.cache.load`: from a sealed memfd on Linux), never the path, so the file
        cannot change between the check and the load.
    """

    def __init__(self, path: Path, sizes: tuple[int, int, int, int], symbol: str = "vpmff_run",
                 image: cache.Image | None = None) -> None:
        self.path = path
        self.nx, self.nw, self.np, self.nrec = sizes
        image = cache.read(path) if image is None else image
        with _LIBS_LOCK:
            lib = _LIBS.get(image.sha256)
            if lib is None:
                lib = _LIBS[image.sha256] = cache.load(image, ctypes.CDLL)
        cache.touch(path)
        fn = getattr(lib, symbol)
        fn.argtypes = [ctypes.c_longlong, ctypes.c_longlong] + [ctypes.c_void_p] * 4
        fn.restype = ctypes.c_int
        self._fn = fn

    def __call__(self, W: np.ndarray, p: np.ndarray, X: np.ndarray, OUT: np.ndarray) -> None:
        R, N = W.shape[0], W.shape[1]
        want = {"W": (W, (R, N, self.nw)), "p": (p, (R, self.np)), "X": (X, (R, N + 1, self.nx)),
                "OUT": (OUT, (R, N, self.nrec))}
        for name, (a, shape) in want.items():
            if a.shape != shape or a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ModelError(f"compiled loop: {name} is {a.dtype} {a.shape}; expected C-contiguous float64 "
                                 f"{shape}")
        rc = self._fn(R, N, W.ctypes.data, p.ctypes.data, X.ctypes.data, OUT.ctypes.data)
        if rc:
            raise ModelError(f"compiled loop {self.path.name}: the driver failed (code {rc})")


def _driver_source(F: ca.Function) -> str:
    """CasADi's C of the sample Function ``loop_step`` followed by the driver ``vpmff_run``: one structure's
    translation unit, whose hash names its library (:func:`_digest`)."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("loop_step.c", {"with_header": False})
        cg.add(F)
        src = Path(cg.generate(tmp + os.sep)).read_text()
    sizes = {"sz_arg": max(1, F.sz_arg()), "sz_res": max(1, F.sz_res()), "sz_iw": max(1, F.sz_iw()),
             "sz_w": max(1, F.sz_w()), "nx": F.size1_in(0), "nw": F.size1_in(1), "np": F.size1_in(2),
             "nrec": F.size1_out(1)}
    return src + _DRIVER_C % sizes


#: The layout of a driver library (its symbol names and calling convention), part of every library's name, so
#: a library of an earlier layout in a shared cache is never loaded as this one.
DRIVER_ABI = "batch-2"


def _digest(source: str, cc: str) -> str:
    text = source + ca.__version__ + DRIVER_ABI + f"record-{cache.RECORD_FORMAT}" + " ".join((cc, *DRIVER_CFLAGS))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _renamed(source: str, digest: str) -> str:
    """One structure's unit with its public names made unique (``loop_step_<digest>``, ``vpmff_run_<digest>``;
    CasADi prefixes its internal names by the function's), so several structures share one unit: the
    arithmetic is the same text, so the same bits."""
    return ("#undef CASADI_PREFIX\n" + source.replace("loop_step", f"loop_step_{digest}")
            .replace("vpmff_run", f"vpmff_run_{digest}"))


def _compile_batch(items: Sequence[tuple[str, str, Path]], cc: str
                   ) -> tuple[dict[str, cache.Image], list[str], str | None]:
    """Compile the structures ``items`` (digest, source, target) as one translation unit, so a batch pays one
    compiler start, header parse and link (about 50 ms each) instead of one per structure; each target
    becomes (a hard link to) the batch library, with its record (:func:`toolbox.core.cache.store`).

    The targets' locks (:func:`toolbox.core.cache.locked`) make a second process that wants the same libraries
    wait for the first and then load them, instead of compiling them again; under them each target is
    checked again, and only what is still missing or rejected is compiled.  Returns the checked bytes of
    each target got, the reasons targets were rejected (for one :class:`CacheWarning` each, issued by the
    caller's thread), and the compiler's message on failure (else None)."""
    directory = cache_dir()
    tag = f"{os.getpid()}.{threading.get_ident()}"
    images: dict[str, cache.Image] = {}
    rejected: list[str] = []
    with cache.locked([t for _, _, t in items]):
        todo = []
        for d, s, t in items:
            image, reason = _checked(t)   # others may have compiled some meanwhile
            if image is not None:
                images[d] = image
            else:
                todo.append((d, s, t))
                if reason:
                    rejected.append(reason)
        if not todo:
            return images, rejected, None
        name = hashlib.sha256("".join(d for d, _, _ in todo).encode()).hexdigest()[:24]
        src_path, partial = directory / f"batch_{name}.{tag}.c", directory / f"batch_{name}.{tag}.so"
        src_path.write_text("".join(_renamed(s, d) for d, s, _ in todo))
        try:
            proc = _run_compiler([cc, *DRIVER_CFLAGS, str(src_path), "-o", str(partial), "-lm"])
            if proc.returncode != 0:
                return images, rejected, proc.stderr.strip()[:200] or f"exit code {proc.returncode}"
            stored = cache.store(partial, [t for _, _, t in todo], " ".join((cc, *DRIVER_CFLAGS)))
            images.update({d: stored[t] for d, _, t in todo})
            return images, rejected, None
        finally:
            for f in (src_path, partial):
                f.unlink(missing_ok=True)


def _warn_once(reason: str, message: str) -> None:
    if reason not in _WARNED:
        _WARNED.add(reason)
        warnings.warn(message, CompilerWarning, stacklevel=4)


def compile_loops(loops: Sequence[Loop], jobs: int | None = None) -> list[CompiledLoop | None]:
    """The compiled library of each loop's structure (:class:`CompiledLoop`), compiling what is missing.

    Each structure is compiled once: kept in memory with the loop's other Functions and on disk under a
    SHA-256 of its C source, the CasADi version, the compiler and :data:`DRIVER_CFLAGS` (a second process
    pays no compile).  Missing libraries compile side by side on ``jobs`` threads (default: the CPU count),
    each a compiler process.  Without a C compiler, or where compiling fails, the entry is None (the
    caller runs the VM) and one :class:`CompilerWarning` per reason is issued.

    A library on disk is loaded only if its bytes match the record of its build (:mod:`toolbox.core.cache`); one
    that does not (cut, foreign, swapped, no record) is compiled again with a :class:`CacheWarning`, never
    loaded.  The bytes are read and hashed once per process and structure (the driver is then kept in
    memory).  After new libraries are added the cache is pruned to its bound (:func:`toolbox.core.cache.prune`).
    A cache folder that is not this user's, or that others may write, is refused
    (:class:`toolbox.errors.CacheError`).
    """
    known = [_CACHE.get(lp.key, {}) for lp in loops]
    if all("driver" in entry for entry in known):   # every structure built before: nothing to look up
        return [entry["driver"] for entry in known]
    cc = _compiler()
    if cc is None:
        if loops:
            _warn_once("none", "no C compiler found (set CC, or install cc/gcc/clang): running the CasADi VM instead")
        return [None] * len(loops)
    directory = cache.ensure_dir()   # refused (CacheError) before anything in it is read
    cache.max_bytes()                # and a bad bound (CacheSettingError) before anything is compiled
    todo: dict[tuple, tuple[Loop, str, str, Path]] = {}
    for lp in loops:
        entry = _cached(lp.key)
        if "driver" not in entry and lp.key not in todo:
            source = _driver_source(lp.step())
            digest = _digest(source, cc)
            todo[lp.key] = (lp, source, digest, directory / f"loop_{digest}.so")
    images: dict[tuple, cache.Image] = {}
    missing = []
    for k, (_, s, d, p) in todo.items():
        image, _ = _checked(p)   # a rejected one is checked again, and warned about, under its lock
        if image is not None:
            images[k] = image
        else:
            missing.append((k, d, s, p))
    errors: dict[tuple, str | None] = {}
    if missing:
        # a unit per compiler process, balanced by source length, largest first
        n = max(1, min(len(missing), jobs or os.cpu_count() or 1))
        batches: list[list] = [[] for _ in range(n)]
        size = [0] * n
        for m in sorted(missing, key=lambda m: -len(m[2])):
            i = size.index(min(size))
            batches[i].append(m)
            size[i] += len(m[2])
        with ThreadPoolExecutor(n) as pool:
            results = pool.map(lambda b: _compile_batch([(d, s, p) for _, d, s, p in b], cc), batches)
            for batch, (got, rejected, err) in zip(batches, results):
                _warn_rejected(rejected)
                for k, d, _, _ in batch:
                    if d in got:
                        images[k] = got[d]
                    else:
                        errors[k] = err
        cache.prune()
    for k, (lp, source, digest, path) in todo.items():
        if k not in images:
            _warn_once("fail", f"compiling the loop with {cc} failed ({errors.get(k)}): running the CasADi VM "
                               "instead")
            _cached(k)["driver"] = None
            continue
        F = lp.step()
        sizes = (F.size1_in(0), F.size1_in(1), F.size1_in(2), F.size1_out(1))
        try:
            drv = CompiledLoop(path, sizes, f"vpmff_run_{digest}", image=images[k])
        except (OSError, AttributeError) as exc:   # checked bytes that do not load: the compiler's fault
            _warn_once("load", f"the compiled loop {path.name} does not load ({exc}): running the CasADi VM instead")
            drv = None
        _cached(k)["driver"] = drv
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

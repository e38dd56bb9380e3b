"""A loop structure as C: the system C compiler, CasADi's generated code of the sample Function, and the driver
library that runs it over samples and runs (:class:`~toolbox.core.compiled.CompiledLoop`), each cached on disk
(:mod:`toolbox.core.cache`).

:mod:`toolbox.core.loop` builds the sample Function (:class:`~toolbox.core.loop.Loop`) and keeps what is built per
structure in memory; this module turns Functions into libraries and knows nothing of the loop's blocks.  Without a
C compiler, or where compiling fails, the caller runs the CasADi virtual machine instead, told by one
:class:`CompilerWarning` per reason.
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
from collections.abc import Hashable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ModelError
from . import cache
from .cache import cache_dir

__all__ = ["CFLAGS", "DRIVER_CFLAGS", "DRIVER_ABI", "CompilerWarning", "CacheWarning", "compile_function",
           "CompiledLoop", "compiler", "compile_drivers"]

#: Flags of the system C compiler for the generated loop (part of the cache key).
#: ``-ffp-contract=off``: no fused multiply-adds, so the compiled loop rounds as the VM does on every CPU.
CFLAGS = ("-O2", "-ffp-contract=off", "-fPIC", "-shared")
_WARNED: set[str] = set()


class CompilerWarning(UserWarning):
    """No C compiler (or the compile failed): the CasADi virtual machine runs instead."""


class CacheWarning(CompilerWarning):
    """A library in the cache did not match the record of its build (cut, foreign, swapped, unrecorded): it was
    compiled again instead of loaded (:mod:`toolbox.core.cache`)."""


def _warn_rejected(reasons: Sequence[str], stacklevel: int = 4) -> None:
    for reason in reasons:
        warnings.warn(f"compiled-loop cache: {reason}; compiled it again instead of loading it", CacheWarning,
                      stacklevel=stacklevel)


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
        The library's bytes, already checked against its record (as :func:`~toolbox.core.loop.compile_loops` has
        them); else they are read from ``path`` and checked here (:func:`toolbox.core.cache.read`, which raises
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
    # stacklevel 5: the caller of toolbox.core.loop.compile_loops' caller (compile_loops -> compiler() or
    # compile_drivers -> here), as when compile_loops warned itself
    if reason not in _WARNED:
        _WARNED.add(reason)
        warnings.warn(message, CompilerWarning, stacklevel=5)


def compiler() -> str | None:
    """The C compiler the loop's libraries are built with: ``$CC`` if it is on the PATH, else the first of cc,
    gcc, clang that is (looked up once per CC and PATH).

    Returns
    -------
    str or None
        The compiler's name; None where there is none, with one :class:`CompilerWarning` per process (the
        caller runs the CasADi VM).
    """
    cc = _compiler()
    if cc is None:
        _warn_once("none", "no C compiler found (set CC, or install cc/gcc/clang): running the CasADi VM instead")
    return cc


def compile_drivers(steps: Mapping[Hashable, ca.Function], cc: str, directory: Path, jobs: int | None = None
                    ) -> dict[Hashable, CompiledLoop | None]:
    """The driver library of each sample Function, loaded from ``directory`` or compiled where it is missing.

    A library's name is a SHA-256 of its C source, the CasADi version, :data:`DRIVER_ABI`, the compiler and
    :data:`DRIVER_CFLAGS`, so a second process pays no compile.  Missing libraries compile side by side on
    ``jobs`` threads (default: the CPU count), each a compiler process running a batch of structures as one
    translation unit.  A library on disk is loaded only if its bytes match the record of its build
    (:mod:`toolbox.core.cache`); one that does not (cut, foreign, swapped, no record) is compiled again with a
    :class:`CacheWarning`, never loaded.  After new libraries are added the cache is pruned to its bound
    (:func:`toolbox.core.cache.prune`).

    Parameters
    ----------
    steps : mapping
        Structure key -> its sample Function ``loop_step(x, w, p) -> (x_next, out)``.
    cc : str
        The compiler (:func:`compiler`).
    directory : Path
        The cache folder, already checked (:func:`toolbox.core.cache.ensure_dir`).
    jobs : int, optional
        Compiler processes at most.

    Returns
    -------
    dict
        Structure key -> its :class:`CompiledLoop`, or None where compiling or loading failed (one
        :class:`CompilerWarning` per reason; the caller runs the VM).
    """
    todo: dict[Hashable, tuple[ca.Function, str, str, Path]] = {}
    for key, F in steps.items():
        source = _driver_source(F)
        digest = _digest(source, cc)
        todo[key] = (F, source, digest, directory / f"loop_{digest}.so")
    images: dict[Hashable, cache.Image] = {}
    missing = []
    for k, (_, s, d, p) in todo.items():
        image, _ = _checked(p)   # a rejected one is checked again, and warned about, under its lock
        if image is not None:
            images[k] = image
        else:
            missing.append((k, d, s, p))
    errors: dict[Hashable, str | None] = {}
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
                _warn_rejected(rejected, stacklevel=5)
                for k, d, _, _ in batch:
                    if d in got:
                        images[k] = got[d]
                    else:
                        errors[k] = err
        cache.prune()
    out: dict[Hashable, CompiledLoop | None] = {}
    for k, (F, _, digest, path) in todo.items():
        if k not in images:
            _warn_once("fail", f"compiling the loop with {cc} failed ({errors.get(k)}): running the CasADi VM "
                               "instead")
            out[k] = None
            continue
        sizes = (F.size1_in(0), F.size1_in(1), F.size1_in(2), F.size1_out(1))
        try:
            out[k] = CompiledLoop(path, sizes, f"vpmff_run_{digest}", image=images[k])
        except (OSError, AttributeError) as exc:   # checked bytes that do not load: the compiler's fault
            _warn_once("load", f"the compiled loop {path.name} does not load ({exc}): running the CasADi VM instead")
            out[k] = None
    return out

"""The closed loop of Fig. 1 (and later Fig. 3) as ONE CasADi Function of one sample.

:class:`Loop` wires :mod:`toolbox.blocks` together; it holds no equations of its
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

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from . import config
from .blocks import Block
from .errors import ModelError

__all__ = ["Loop", "RawRun", "clear_cache", "cache_info", "compile_function", "CompilerWarning", "cache_dir"]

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


def cache_dir() -> Path:
    """Where compiled loops are kept: ``$VPMFF_CACHE_DIR`` or ``~/.cache/vpmff``."""
    return Path(os.environ.get("VPMFF_CACHE_DIR") or Path.home() / ".cache" / "vpmff")


def _compiler() -> str | None:
    cc = os.environ.get("CC")
    if cc and shutil.which(cc):
        return cc
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return name
    return None


def compile_function(fn: ca.Function) -> ca.Function:
    """``fn`` generated as C, compiled with the system compiler and loaded with ``casadi.external``.

    The shared library is cached on disk under a SHA-256 of the generated source, the CasADi
    version and the flags, so a second run (in any process) pays no compile.  Without a compiler,
    or if compiling fails, ``fn`` itself (the virtual machine) is returned, with one
    :class:`CompilerWarning` per reason.
    """
    cc = _compiler()
    if cc is None:
        if "none" not in _WARNED:
            _WARNED.add("none")
            warnings.warn("no C compiler found (set CC, or install cc/gcc/clang): running the CasADi VM instead",
                          CompilerWarning, stacklevel=3)
        return fn
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(fn.name() + ".c", {"with_header": False})
        cg.add(fn)
        src_path = Path(cg.generate(tmp + os.sep))
        src = src_path.read_bytes()
        key = hashlib.sha256(src + ca.__version__.encode() + " ".join((cc, *CFLAGS)).encode()).hexdigest()[:24]
        target = cache_dir() / f"{fn.name()}_{key}.so"
        if not target.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            partial = target.with_suffix(f".{os.getpid()}.tmp")
            proc = subprocess.run([cc, *CFLAGS, str(src_path), "-o", str(partial), "-lm"], capture_output=True,
                                  text=True)
            if proc.returncode != 0:
                if "fail" not in _WARNED:
                    _WARNED.add("fail")
                    warnings.warn(f"compiling the loop with {cc} failed ({proc.stderr.strip()[:200]}): running the "
                                  "CasADi VM instead", CompilerWarning, stacklevel=3)
                return fn
            os.replace(partial, target)  # atomic: parallel workers never load a half-written library
    return ca.external(fn.name(), str(target))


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
        warnings.warn("toolbox.loop.DEFAULT_COMPILED is replaced by toolbox.config.defaults['compiled']",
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

    def pack_signals(self, N: int) -> np.ndarray:
        """The exogenous inputs, shape (nw, N), stored column-major (sample by sample) as CasADi reads them."""
        idx = self.exo_index
        W = np.zeros((N, sum(n for _, n in self._meta["exo"])))
        for b in self.blocks:
            for k, v in b.signals(N).items():
                W[:, idx[k]] = np.asarray(v, float).T
        return W.T

    def run(self, N: int, x0: Mapping[str, Any] | None = None, compiled: bool | None = None) -> RawRun:
        """Roll the loop over N samples and return the recorded signals and the states.

        The rolled Function is evaluated through a CasADi ``FunctionBuffer`` on numpy
        memory: no conversion to and from ``DM`` (which costs as much as the loop).
        ``compiled``: use the generated-C loop (default: :func:`toolbox.config.compiled_default`).
        """
        use_c = config.compiled_default() if compiled is None else compiled
        x_init = self.pack_x0(x0)
        W = np.ascontiguousarray(self.pack_signals(N).T)   # (N, nw): column-major (nw, N)
        p = self.pack_params()
        X = np.empty((N, self.nx))                          # column-major (nx, N)
        OUT = np.empty((N, len(self.record)))               # column-major (nrec, N)
        # long runs go in chunks of CHUNK samples, the state carried across: building a mapaccum of
        # 10^5 samples takes ~10 s, evaluating it 0.3 s, so one chunk Function serves any length
        # (plus one for the remainder)
        x_k = x_init
        for start in range(0, N, CHUNK):
            n = min(CHUNK, N - start)
            buf, evaluate = self.rolled(n, use_c).buffer()
            args = (np.ascontiguousarray(x_k), W[start:start + n], p)  # kept alive until evaluate()
            results = (X[start:start + n], OUT[start:start + n])
            for i, a in enumerate(args):
                if a.size:
                    buf.set_arg(i, memoryview(a))
            for i, a in enumerate(results):
                if a.size:
                    buf.set_res(i, memoryview(a))
            evaluate()
            x_k = X[start + n - 1] if self.nx else x_k
        states = np.vstack([x_init[None, :], X])
        return RawRun({r: OUT[:, i] for i, r in enumerate(self.record)}, states, self.state_index)

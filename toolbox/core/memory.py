"""Bounds before work: a run's memory estimated when it is prepared, and refused if it cannot fit.

A run that cannot fit used to start, allocate for seconds and end in a ``MemoryError`` traceback (N = 10^8 asked
for 15.6 GiB of scratch buffers).  Now every way of running estimates its peak from the loop's sizes before it
allocates the large buffers, and :func:`check` refuses it with :class:`~toolbox.errors.RunTooLargeError`,
the estimate and the bound in the message.

The bound is ``toolbox.config.defaults["max_memory_mb"]``, else ``VPMFF_MAX_MEMORY_MB`` (the CLI's
``--max-memory`` sets it, so sweep workers inherit it), else what the machine has available now (Linux:
``MemAvailable`` of ``/proc/meminfo``, and the cgroup's ``memory.max`` less its ``memory.current`` where a limit is
set).  Where none of these can be read, nothing is refused.

The estimates (bytes; N samples, ``nw`` exogenous inputs, ``nx`` states, ``nrec`` recorded signals a sample) are
upper bounds of what the code allocates, checked against ``tracemalloc`` peaks in tests/test_memory.py:

* :func:`run_bytes` ``"simulate"``: the inputs twice (the blocks' arrays and the packed W), the state trajectory,
  the outputs, and :data:`SCENARIO_ARRAYS` + :data:`WORK_ARRAYS` arrays of N (the scenario's signals, the metrics'
  temporaries);
* ``"stream"``: the blocks' inputs and the scenario's arrays for N, and one chunk of W, X and OUT;
* :func:`lifted_bytes`: the N x N lifted ILC problem, :data:`LIFTED_COPIES` dense N x N float64 matrices (by
  solver);
* :func:`table_bytes`: a table file parsed streamed into one float64 array of its rows.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from .. import config
from ..errors import RunTooLargeError, ScenarioTypeError

__all__ = ["LIFTED_COPIES", "SCENARIO_ARRAYS", "WORK_ARRAYS", "available_bytes", "check", "format_bytes",
           "lifted_bytes", "limit", "parse_mb", "run_bytes", "table_bytes"]

#: Arrays of N float64 a scenario holds for a run: t, theta, the disturbance, the reference (with its preview).
SCENARIO_ARRAYS = 4
#: Further arrays of N the run makes beside its buffers (the metrics' temporaries, a noise draw, copies of a
#: signal): an allowance, checked by the tracemalloc test.
WORK_ARRAYS = 12
#: Dense N x N float64 matrices the lifted norm-optimal ILC holds at its peak, by solver
#: (:class:`toolbox.parts.ilc.NormOptimalUpdate`): ``cvxpy`` (T and cvxpy's canonicalised copies of it, dense and
#: sparse: tracemalloc's peak of building and solving it once was 18.0 of them at N = 600 and 15.5 at N = 1200,
#: fig5b); ``direct`` unbounded (T, T^T T, H and its Cholesky factor: 3.0 measured); ``direct`` with ``u_max``
#: (the free block and its factor besides: 4.8; its OSQP fallback 6.4 in Python plus a KKT factor of up to 2
#: more in C, which tracemalloc does not see).  Each allowance leaves room above the measured peak.
LIFTED_COPIES = {"cvxpy": 24, "direct": 4, "direct_bounded": 9}
_FLOAT = 8


def format_bytes(n: float) -> str:
    """Bytes in binary units, 3 significant digits (``15.6 GiB``)."""
    for unit, scale in (("GiB", 2 ** 30), ("MiB", 2 ** 20), ("KiB", 2 ** 10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} B"


def available_bytes() -> int | None:
    """What the machine can give this process now (module docstring), or None where it cannot be read."""
    found = []
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
                    break
    except (OSError, ValueError, IndexError):
        pass
    cg = Path("/sys/fs/cgroup")
    try:
        cap = (cg / "memory.max").read_text().strip()
        if cap != "max":
            found.append(int(cap) - int((cg / "memory.current").read_text().strip()))
    except (OSError, ValueError):
        pass
    return max(0, min(found)) if found else None


def parse_mb(value, source: str) -> float:
    """A memory bound in MiB (a number or its text), > 0; ScenarioTypeError naming ``source`` otherwise."""
    try:
        mb = float(value)
    except (TypeError, ValueError):
        mb = float("nan")
    if isinstance(value, bool) or not (math.isfinite(mb) and mb > 0):
        raise ScenarioTypeError(f"{source} = {value!r}: expected a number of MiB > 0")
    return mb


def limit() -> tuple[int | None, str]:
    """The bound in bytes, and a phrase that says what it is and where it comes from (for the message)."""
    value = config.defaults["max_memory_mb"]
    source = "toolbox.config.defaults['max_memory_mb']"
    if value is None and os.environ.get("VPMFF_MAX_MEMORY_MB", "").strip():
        value, source = os.environ["VPMFF_MAX_MEMORY_MB"].strip(), "VPMFF_MAX_MEMORY_MB (or --max-memory)"
    if value is not None:
        return int(parse_mb(value, source) * 2 ** 20), f"the bound {source} is {value} MiB"
    avail = available_bytes()
    return avail, f"the memory available now is {format_bytes(avail or 0)}"


def check(need: int, what: str, detail: str) -> None:
    """Refuse ``what`` if ``need`` bytes exceed :func:`limit`.

    Raises
    ------
    RunTooLargeError
        Naming what, the estimate and its terms (``detail``), and the bound with its source.
    """
    bound, phrase = limit()
    if bound is not None and need > bound:
        raise RunTooLargeError(f"{what} needs about {format_bytes(need)} ({detail}); {phrase}: shorten the run, "
                               "stream it (simulate_stream), or raise the bound with --max-memory MB / "
                               "VPMFF_MAX_MEMORY_MB")


def _sizes(loop) -> tuple[int, int, int]:
    nw = max((sl.stop for sl in loop.exo_index.values()), default=0)
    return nw, loop.nx, len(loop.record)


def run_bytes(loop, N: int, how: str = "simulate", chunk: int = 100_000, runs: int = 1) -> tuple[int, str]:
    """The peak bytes of ``runs`` runs of ``loop`` over N samples (module docstring), and the terms in words."""
    nw, nx, nrec = _sizes(loop)
    if how == "stream":
        n = min(chunk, N)
        per_run = _FLOAT * (N * (nw + SCENARIO_ARRAYS) + n * (nw + nx + nrec + 1))
        detail = (f"N = {N} samples of {nw} inputs and {SCENARIO_ARRAYS} scenario signals, and chunks of {n} "
                  f"samples of {nw + nx + nrec} values")
    elif how == "simulate":
        per_sample = 2 * nw + (nx + 1) + nrec + SCENARIO_ARRAYS + WORK_ARRAYS
        per_run = _FLOAT * N * per_sample
        detail = (f"N = {N} samples x {per_sample} float64: {nw} inputs twice, {nx} states, {nrec} recorded "
                  f"signals, {SCENARIO_ARRAYS + WORK_ARRAYS} scenario and work arrays")
    else:
        raise ValueError(f"run_bytes: how = {how!r}; expected 'simulate' or 'stream'")
    if runs > 1:
        detail += f", for each of {runs} runs held together"
    return per_run * runs, detail


def lifted_bytes(N: int, backend: str = "cvxpy", bounded: bool = False) -> tuple[int, str]:
    """The peak bytes of the lifted N x N ILC problem (module docstring) solved by ``backend`` (with bounds on u
    or not), and the terms in words."""
    key = "direct_bounded" if backend == "direct" and bounded else backend
    n = LIFTED_COPIES[key]
    return n * _FLOAT * N * N, f"{n} dense {N} x {N} float64 matrices"


def table_bytes(rows: int) -> tuple[int, str]:
    """The bytes of a table of ``rows`` rows parsed into float64 (module docstring), and the terms in words."""
    return _FLOAT * rows, f"{rows} rows of float64"

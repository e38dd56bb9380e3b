"""Progress on stderr for anything that takes more than about two seconds (issue 32): studies, ILC trials, sweeps,
identification, the NLP law.

:class:`Progress` is a tqdm bar on a terminal and, on a stream that is not one (a CI log, a pipe), a plain line
every 10 % or 10 s, so a log gets lines and not carriage returns.  Either appears only once the work has run
:data:`SHOW_AFTER_S`, so short calls stay silent.  :func:`activity` wraps a whole job whose number of steps is not
known in advance (a study): it counts the runs as they finish (:func:`tick`, called by every run) and shows the
count, the rate and the time; the bars of the work inside it (a study's ILC trials) are then not shown, so one
job gives one line of progress.

Silenced by ``toolbox.config.defaults["progress"] = False``, by ``VPMFF_QUIET=1`` in the environment (inherited by
sweep workers) or by the CLI's global ``--quiet``.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Iterator
from typing import Any

__all__ = ["SHOW_AFTER_S", "LOG_EVERY_S", "Progress", "activity", "tick", "enabled", "inside_activity"]

#: Work shorter than this shows no progress [s].
SHOW_AFTER_S = 2.0
#: On a stream that is not a terminal, a line at least this often [s] (and at every tenth of a known total).
LOG_EVERY_S = 10.0

_ACTIVE: list[Progress] = []


def enabled() -> bool:
    """Whether progress is shown: ``config.defaults["progress"]`` (None: unless ``VPMFF_QUIET=1``)."""
    from .. import config

    value = config.defaults.get("progress")
    if value is None:
        return os.environ.get("VPMFF_QUIET", "") != "1"
    return bool(value)


class Progress:
    """A progress display of ``total`` steps (None: unknown) named ``desc``; ``update(n, **postfix)`` after each
    step, ``close()`` at the end (or use it as a context manager).

    Nothing is shown when :func:`enabled` is False, inside an :func:`activity` (unless ``outer``), or before the
    work has run :data:`SHOW_AFTER_S`.
    """

    def __init__(self, total: int | None, desc: str, unit: str = "run", initial: int = 0, stream=None,
                 outer: bool = False) -> None:
        self.total, self.desc, self.unit, self.done, self.started = total, desc, unit, initial, initial
        self.stream = sys.stderr if stream is None else stream
        self.t0, self.last, self.postfix = time.perf_counter(), 0.0, ""
        self.show = enabled() and (outer or not _ACTIVE)
        self.bar = None
        self.lines, self.pid, self.where = 0, os.getpid(), ""
        if self.show and getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, unit=unit, file=self.stream, smoothing=0.1,
                            delay=SHOW_AFTER_S, dynamic_ncols=True)

    def update(self, n: int = 1, **postfix: Any) -> None:
        self.done += n
        if postfix:
            self.postfix = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                     for k, v in postfix.items())
        if not self.show:
            return
        if self.bar is not None:
            if postfix:
                self.bar.set_postfix_str(self.postfix, refresh=False)
            self.bar.update(n)
            return
        now = time.perf_counter() - self.t0
        if now < SHOW_AFTER_S and self.done != self.total:
            return
        step = max(1, (self.total or 0) // 10)
        at_step = self.total is not None and ((self.done - self.started) // step
                                             != (self.done - n - self.started) // step)
        if self.done == self.total or at_step or now - self.last >= LOG_EVERY_S or self.lines == 0:
            self._line(now)

    def _line(self, now: float) -> None:
        rate = (self.done - self.started) / now if now > 0 else float("nan")
        if self.total is not None:
            eta = (self.total - self.done) / rate if rate > 0 else float("nan")
            text = f"{self.desc}: {self.done}/{self.total} {self.unit}s, {rate:.3g} {self.unit}s/s, ETA {eta:.0f} s"
        else:
            text = f"{self.desc}: {self.done} {self.unit}s in {now:.1f} s, {rate:.3g} {self.unit}s/s{self.where}"
        print(text + (f", {self.postfix}" if self.postfix else ""), file=self.stream, flush=True)
        self.last, self.lines = now, self.lines + 1

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.show and self.lines and self.total is None:   # the count's last value, if any line was shown
            self._line(time.perf_counter() - self.t0)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@contextlib.contextmanager
def activity(desc: str, unit: str = "run", stream=None) -> Iterator[Progress]:
    """A job of an unknown number of runs (a study): every :func:`tick` inside counts one; one display for it.
    Runs in worker processes (a study's pool) are not counted: the line says "in this process"."""
    p = Progress(None, desc, unit, stream=stream, outer=True)
    p.where = " (in this process)"
    _ACTIVE.append(p)
    try:
        yield p
    finally:
        _ACTIVE.remove(p)
        p.close()


def inside_activity() -> bool:
    """Whether an :func:`activity` is open (its count is the progress shown)."""
    return bool(_ACTIVE)


def tick(n: int = 1) -> None:
    """``n`` runs finished: counted by the innermost :func:`activity`, if one is open in this process (a forked
    worker inherits the list: its runs are not the parent's to print)."""
    if _ACTIVE and _ACTIVE[-1].pid == os.getpid():
        _ACTIVE[-1].update(n)

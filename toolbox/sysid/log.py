"""The one log format of an experiment on a machine, as :mod:`toolbox.sysid` documents it: it lives in
:mod:`toolbox.core.log` (the learner of :mod:`toolbox.learning` reads it too, and sits beside this package, not
above it); this module is its name here."""

from __future__ import annotations

from ..core.log import COLUMNS, MIN_SAMPLES, REQUIRED, T_RTOL, Log, read_log, write_log

__all__ = ["COLUMNS", "MIN_SAMPLES", "REQUIRED", "T_RTOL", "Log", "read_log", "write_log"]

"""System identification from experiments (issue 28): the log of an experiment on a machine
(:mod:`~toolbox.sysid.log`), excitation signals, the frequency response with its coherence or variance, a
parametric fit, and the closed-loop experiment simulated on any scenario's plant.

Named ``sysid`` so as not to clash with ``[method] identification``, which is theta's regression.
"""

from __future__ import annotations

from .log import COLUMNS, Log, read_log, write_log

__all__ = ["COLUMNS", "Log", "read_log", "write_log"]

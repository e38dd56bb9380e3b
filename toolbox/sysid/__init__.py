"""System identification from experiments (issue 28): the log of an experiment on a machine
(:mod:`~toolbox.sysid.log`), excitation signals (:mod:`~toolbox.sysid.excitation`), the frequency response with
its coherence or variance (:mod:`~toolbox.sysid.frf`), a parametric fit (:mod:`~toolbox.sysid.fit`, with
:mod:`~toolbox.sysid.continuous` and the output-error :mod:`~toolbox.sysid.oe`), and ``identify``, which writes
a model and its report (:mod:`~toolbox.sysid.identify`).

Named ``sysid`` so as not to clash with ``[method] identification``, which is theta's regression.
"""

from __future__ import annotations

from .excitation import Chirp, Multisine, crest_factor, log_chirp, multisine
from .fit import fit, fit_frf
from .frf import ClosedLoopBiasWarning, FRFEstimate, estimate_frf, is_closed_loop
from .identify import Identified, identify
from .log import COLUMNS, Log, read_log, write_log
from .model import FitResult, read_model, write_model
from .oe import fit_oe

__all__ = ["COLUMNS", "Log", "read_log", "write_log",
           "Chirp", "Multisine", "crest_factor", "log_chirp", "multisine",
           "ClosedLoopBiasWarning", "FRFEstimate", "estimate_frf", "is_closed_loop",
           "FitResult", "fit", "fit_frf", "fit_oe", "read_model", "write_model",
           "Identified", "identify"]

"""Variable-parameter-model-based feedforward compensation for tracking control.

An implementation of Zhang, Wang & Tomizuka, "A Variable-Parameter-Model-Based
Feedforward Compensation Method for Tracking Control", IEEE/CAA J. Autom. Sinica
7(3), 2020: the servo loop of Fig. 1 rolled in CasADi, with the paper's models,
scenarios and baselines.
"""

from __future__ import annotations

import functools as _functools
import warnings as _warnings
from importlib.metadata import PackageNotFoundError, version

from . import compat

compat.install()   # the module paths from before the subpackages keep working, with a DeprecationWarning

from . import config, errors, machines, paper  # noqa: E402  (machines and paper register their scenarios)
from .assembly import assemble  # noqa: E402  (assemble registers the built-in kinds)
from .assembly.methods import Method, parse_method  # noqa: E402
from .assembly.validate import load_scenario, validate  # noqa: E402
from .core import registry, systems  # noqa: E402
from .core.registry import load_plugins  # noqa: E402
from .learning import Learned, learn, run_machine  # noqa: E402
from .parts import ilc as _ilc  # noqa: E402
from .run import trials  # noqa: E402
from .run.simulate import (  # noqa: E402
    Result,
    Run,
    build_loop,
    simulate,
    simulate_many,
    simulate_methods,
    simulate_stream,
)
from .run.sweep import read_sweep  # noqa: E402
from .scenario import Scenario  # noqa: E402


@_functools.wraps(trials.run_trials)
def _run_trials_moved(*args, **kwargs):
    _warnings.warn("toolbox.ilc.run_trials moved to toolbox.run.trials.run_trials", DeprecationWarning,
                   stacklevel=2)
    return trials.run_trials(*args, **kwargs)


_ilc.run_trials = _run_trials_moved  # the old name keeps working, with a warning

try:
    __version__ = version("vpmff-toolbox")
except PackageNotFoundError:  # running from a checkout without installing
    __version__ = "0.0.0+unknown"

__all__ = [
    "Learned",
    "Method",
    "learn",
    "run_machine",
    "assemble",
    "config",
    "Result",
    "Scenario",
    "build_loop",
    "errors",
    "load_plugins",
    "load_scenario",
    "validate",
    "machines",
    "paper",
    "registry",
    "parse_method",
    "simulate",
    "simulate_many",
    "simulate_stream",
    "read_sweep",
    "simulate_methods",
    "Run",
    "systems",
    "trials",
    "__version__",
]

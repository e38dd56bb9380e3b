"""Variable-parameter-model-based feedforward compensation for tracking control.

An implementation of Zhang, Wang & Tomizuka, "A Variable-Parameter-Model-Based
Feedforward Compensation Method for Tracking Control", IEEE/CAA J. Autom. Sinica
7(3), 2020: the servo loop of Fig. 1 rolled in CasADi, with the paper's models,
scenarios and baselines.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from . import errors, paper, systems
from .methods import Method, parse_method
from .scenario import Scenario, load_scenario
from .simulate import Result, build_loop, simulate, simulate_methods

try:
    __version__ = version("vpmff-toolbox")
except PackageNotFoundError:  # running from a checkout without installing
    __version__ = "0.0.0+unknown"

__all__ = [
    "Method",
    "Result",
    "Scenario",
    "build_loop",
    "errors",
    "load_scenario",
    "paper",
    "parse_method",
    "simulate",
    "simulate_methods",
    "systems",
    "__version__",
]

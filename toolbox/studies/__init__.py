"""Studies: one module each, an importable ``run(config) -> results`` and a thin ``main(out_dir)``.

``python -m toolbox study NAME`` dispatches here, so a study works from any folder
after ``pip install .``.  The top-level ``studies/`` folder holds thin batch scripts
over these modules and the specs users copy and edit.
"""

from __future__ import annotations

from importlib import import_module
from types import ModuleType

from ..errors import ScenarioKeyError

__all__ = ["STUDIES", "get_study"]

_NAMES = ("paper", "baselines", "estimators", "dob_claim", "unstable_zero", "ilc", "long_run", "design", "multi_vpm",
          "seek_tuning", "machines", "basis_ff", "sysid", "learning", "robustness", "own_plant")


def _load() -> dict[str, ModuleType]:
    return {name: import_module(f"{__name__}.{name}") for name in _NAMES}


#: Every study by name (``python -m toolbox study NAME``): name -> its module.
STUDIES: dict[str, ModuleType] = _load()


def get_study(name: str) -> ModuleType:
    if name not in STUDIES:
        raise ScenarioKeyError(f"unknown study {name!r}; expected one of {', '.join(STUDIES)}")
    return STUDIES[name]

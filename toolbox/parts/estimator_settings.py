"""The theta estimators' settings: theta's bounds (Assumption 1) and the ``[estimator]`` table, one sub-table per
estimator (``[estimator.seek]``, ``.qp``, ``.rls``, a plugin's by its name), with every key documented.

The estimators themselves (their steps, written once on :class:`toolbox.parts.estimators.Ops`) are in
:mod:`toolbox.parts.estimators`; the settings are data, read when a scenario is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ..core.registry import estimator_kind, estimator_names
from ..core.schema import check_int, check_number, check_table
from ..core.sections import KeyRow, Section, key_rows, register_section
from ..errors import ScenarioError, ScenarioKeyError, ScenarioTypeError

__all__ = ["SEEK_UPDATES", "Bounds", "SeekSettings", "QPSettings", "RLSSettings", "EstimatorSettings",
           "ESTIMATOR_KEY_DOCS"]

#: The seek's two readings of eq. (19) (``[method.seek] update``).
SEEK_UPDATES = ("gradient_sign", "difference_sign")


@dataclass(frozen=True)
class Bounds:
    """The constraint of Assumption 1, theta in [lo, hi], with 0 < lo < hi (F(z, theta) divides by theta)."""

    lo: float
    hi: float

    def __post_init__(self) -> None:
        lo, hi = self.lo, self.hi
        for name, v in (("lower", lo), ("upper", hi)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ScenarioTypeError(f"theta bounds: {name} bound {v!r} is not a finite number")
        if not lo < hi:
            raise ScenarioError(f"theta bounds: lower {lo!r} must be < upper {hi!r} (an empty or inverted range)")
        if lo <= 0:
            raise ScenarioError(
                f"theta bounds: lower {lo!r} must be > 0 (the feedforward F(z) / theta divides by theta)"
            )

    def clip(self, theta: np.ndarray) -> np.ndarray:
        return np.clip(theta, self.lo, self.hi)


@dataclass(frozen=True)
class SeekSettings:
    """Algorithm 1 (see the module docstring).

    The paper gives none of these values.  The defaults are the choice of the study
    ``python -m toolbox study seek_tuning`` (:mod:`toolbox.studies.seek_tuning`; its table is in
    the README, and ``tests/test_seek_tuning.py`` recomputes the chosen row): the setting of least
    RMS distance from the bounded closed form (the exact minimiser of the same J) on Fig. 5(a)-(e),
    with at most 20 evaluations of J per sample on average, by a three-stage coordinate search.
    Against the first round's unsourced values (kappa 1e-3, N_max 20, m 7, h 250, delta 1e-9,
    xi_max 0.05) the search kept kappa, N_max, h, the update and xi_max, and changed m 7 -> 15 and
    delta 1e-9 -> 1e-6: training distance 4.5e-4 -> 2.6e-4, validation (cases beyond the paper)
    3.2e-4 -> 2.9e-4.

    ``delta`` acts: it ends the seek on about 0.6 % of the training samples (where theta stops
    moving).  ``xi_max`` does not: the seek moves at most (N_max - 1) kappa = 0.019 per period,
    so any xi_max above that is out of reach.  The study's bound values that bind (0.002 to 0.01)
    cost distance (8.7e-4 to 2.4e-3), and every value from 0.02 up ties; the first round's 0.05 is
    kept, and a user who raises kappa or N_max past it gets the bound of (19)'s paragraph.

    The setting that tracks best is another: kappa 1e-4 (the study's "least T" row) tracks within
    1.23x of the closed form on the training set against 2.26x, but sits 10x further from it in
    theta, because it cannot follow the jumps of the closed form under a disturbance (43) or the
    switch (45).  The default follows the stated criterion (the estimator's own job), not tracking.
    """

    n_max: int = 20          # evaluations of J per control period (N_max)
    kappa: float = 1e-3      # step of the sign-based update (19): precision kappa/2
    delta: float = 1e-6      # stop when |eps_j| < delta (output units)
    xi_max: float = 0.05     # |sum of increments| per period (the paper's phi); out of reach at the defaults
    m: int = 15              # values tested for the initial value theta(k-1) + theta_opt(k)
    h: int = 250             # every h samples the m tested values are random (0: never)
    seed: int = 0            # of those random values
    update: str = "gradient_sign"

    def __post_init__(self) -> None:
        check_int(self.n_max, "estimator.seek.n_max", minimum=1)
        check_int(self.m, "estimator.seek.m", minimum=0)
        check_int(self.h, "estimator.seek.h", minimum=0)
        check_int(self.seed, "estimator.seek.seed", minimum=0)
        check_number(self.kappa, "estimator.seek.kappa", positive=True)
        check_number(self.xi_max, "estimator.seek.xi_max", positive=True)
        check_number(self.delta, "estimator.seek.delta", nonnegative=True)
        if self.update not in SEEK_UPDATES:
            raise ScenarioKeyError(
                f"estimator.seek.update = {self.update!r}: expected one of {', '.join(SEEK_UPDATES)}")


@dataclass(frozen=True)
class QPSettings:
    """The ``qp`` estimator's settings (``[estimator.qp]``)."""

    rho: float = 0.0         # weight on theta - theta(k-1)
    window: int = 1          # samples in the least-squares window (W)

    def __post_init__(self) -> None:
        check_number(self.rho, "estimator.qp.rho", nonnegative=True)
        check_int(self.window, "estimator.qp.window", minimum=1)


@dataclass(frozen=True)
class RLSSettings:
    """The ``rls`` estimator's settings (``[estimator.rls]``)."""

    forgetting: float = 0.9    # lambda in (0, 1]: memory of about 1/(1 - lambda) samples
    p0: float = 100.0          # initial covariance
    p_max: float = 1e6         # covariance cap (anti-windup)

    def __post_init__(self) -> None:
        check_number(self.forgetting, "estimator.rls.forgetting", interval=(0.0, 1.0, "(]"))
        check_number(self.p0, "estimator.rls.p0", positive=True)
        check_number(self.p_max, "estimator.rls.p_max", positive=True)


@dataclass(frozen=True)
class EstimatorSettings:
    """The ``[estimator]`` table: the guard and one sub-table per estimator (a plugin estimator's
    settings in ``plugins``, as (name, settings) pairs)."""

    guard: float | None = None   # None: 1e-3 * max|r| of the scenario
    seek: SeekSettings = field(default_factory=SeekSettings)
    qp: QPSettings = field(default_factory=QPSettings)
    rls: RLSSettings = field(default_factory=RLSSettings)
    plugins: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if self.guard is not None:
            check_number(self.guard, "estimator.guard", nonnegative=True)

    def of(self, name: str) -> Any:
        """The settings of estimator ``name`` (its defaults where the table gave none; None if it has none)."""
        if name in _BUILTIN_TABLES:
            return getattr(self, name)
        for key, value in self.plugins:
            if key == name:
                return value
        return estimator_kind(name).default_settings()

    @classmethod
    def from_table(cls, table: Mapping[str, Any]) -> EstimatorSettings:
        kinds = {name: estimator_kind(name).settings_class for name in estimator_names()
                 if estimator_kind(name).settings_class is not None}
        check_table(table, "estimator", ("guard", *kinds))
        sub, plugins = {}, []
        for name, klass in kinds.items():
            t = check_table(table.get(name, {}), f"estimator.{name}", [f.name for f in fields(klass)])
            if name in _BUILTIN_TABLES:
                sub[name] = klass(**t)
            elif t:
                plugins.append((name, klass(**t)))
        return cls(guard=table.get("guard"), plugins=tuple(plugins), **sub)

    def to_table(self) -> dict[str, Any]:
        out: dict[str, Any] = {} if self.guard is None else {"guard": self.guard}
        for name in _BUILTIN_TABLES:
            obj = getattr(self, name)
            out[name] = {f.name: getattr(obj, f.name) for f in fields(obj)}
        for name, obj in self.plugins:
            out[name] = {f.name: getattr(obj, f.name) for f in fields(obj)}
        return out

    def guard_for(self, reference: np.ndarray) -> float:
        return self.guard if self.guard is not None else 1e-3 * float(np.max(np.abs(reference)))


#: The estimators whose settings are fields of EstimatorSettings (the others: ``plugins``).
_BUILTIN_TABLES = ("seek", "qp", "rls")


# ---------------------------------------------------------------------------- the [estimator] table
#: One line per key of ``[estimator]`` and its sub-tables (the schema reference).
ESTIMATOR_KEY_DOCS: dict[str, dict[str, str]] = {
    "estimator": {"guard": "hold theta while the regressors' norm is below it (output units); none: 1e-3 max|r|"},
    "seek": {"n_max": "evaluations of J per control period (N_max of Algorithm 1)",
             "kappa": "step of the sign-based update (19): precision kappa / 2",
             "delta": "stop when |eps_j| < delta (output units)",
             "xi_max": "bound on the sum of increments per period (the paper's phi)",
             "m": "values tested for the initial value theta(k-1) + theta_opt(k)",
             "h": "every h samples the m tested values are random (0: never)", "seed": "of those random values",
             "update": f"the update law: {', '.join(SEEK_UPDATES)}"},
    "qp": {"rho": "weight on theta - theta(k-1), >= 0", "window": "samples in the least-squares window W, >= 1"},
    "rls": {"forgetting": "lambda in (0, 1]: a memory of about 1 / (1 - lambda) samples",
            "p0": "initial covariance, > 0", "p_max": "covariance cap (anti-windup), > 0"},
}


def _estimator_rows() -> list:
    rows = key_rows(EstimatorSettings, skip=("seek", "qp", "rls", "plugins"), docs=ESTIMATOR_KEY_DOCS["estimator"])
    for name in estimator_names():
        klass = estimator_kind(name).settings_class
        if klass is not None:
            rows += [KeyRow(f"{name}.{r.name}", r.type, r.default, r.doc)
                     for r in key_rows(klass, docs=ESTIMATOR_KEY_DOCS.get(name))]
    return rows


register_section(Section(
    "estimator", lambda t, ctx: EstimatorSettings.from_table({} if t is None else t),
    lambda e, wctx: None if e == EstimatorSettings() else e.to_table(),
    "the theta estimators' settings: guard, and one sub-table [estimator.NAME] each", order=70,
    keys=_estimator_rows))

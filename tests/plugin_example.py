"""A plugin as a user would write one: an estimator, a feedforward kind and a plant kind, registered from
outside the toolbox (``python -m toolbox --plugin tests.plugin_example ...``).

``nlms``
    Normalised LMS on y = theta phi: theta(k) = clip(theta(k-1) + mu phi (y - theta(k-1) phi) /
    (phi^2 + eps), lo, hi), held while |phi| < guard.  ``mu`` is a parameter of the sample Function
    (a sweep over it reuses the loop); ``[estimator.nlms] mu, eps``.
``fixed_smooth``
    The fixed inverse z^-d M^-1 followed by the scenario's Q filter on u_ff (a smoothed kick).
``offset_plant``
    The variable-gain plant with a constant output offset, ``[plant.params] offset``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolbox.assembly.assemble import Parts
from toolbox.core.blocks import LTIBlock
from toolbox.core.registry import (
    EstimatorKind,
    FeedforwardKind,
    PlantKind,
    plant_kind,
    register_estimator,
    register_feedforward,
    register_plant,
)
from toolbox.errors import ScenarioKeyError, ScenarioTypeError
from toolbox.parts.feedforward import FixedFeedforward
from toolbox.parts.plant import VariableGainPlant


@dataclass(frozen=True)
class NLMSSettings:
    mu: float = 0.5
    eps: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("mu", "eps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ScenarioTypeError(f"estimator.nlms.{name} = {v!r}: expected a finite number > 0")


def nlms_step(ops, s, y, phi, theta_prev, lo, hi, guard, state, candidates):
    small = ops.fabs(phi) < guard
    upd = ops.clip(theta_prev + s.mu * phi * (y - theta_prev * phi) / (phi * phi + s.eps), lo, hi)
    return ops.where(small, theta_prev, upd), {}, {"steps": ops.where(small, 0.0, 1.0)}


NLMS = register_estimator(EstimatorKind("nlms", nlms_step, NLMSSettings, continuous=("mu", "eps"),
                                        summary="normalised LMS (a plugin: tests/plugin_example.py)"))


def build_fixed_smooth(ctx) -> Parts:
    G, p = ctx.inverse()
    raw = FixedFeedforward(tf=G, index=p, name="feedforward_raw", output_name="u_ff_raw")
    smooth = LTIBlock("feedforward", ctx.scenario.q_tf, "u_ff_raw", "u_ff")
    front = ctx.unit_gain()
    return Parts(smooth, (raw, *front), ctx.dob(), ("theta_m",) if front else (), preview=p)


FIXED_SMOOTH = register_feedforward(FeedforwardKind(
    "fixed_smooth", build_fixed_smooth, "the fixed inverse smoothed by Q (a plugin: tests/plugin_example.py)"))


@dataclass(frozen=True)
class OffsetPlant(VariableGainPlant):
    """y = theta P[u + d] + offset."""

    offset: float = 0.0

    def params(self):
        return {**super().params(), "offset": np.array([self.offset])}

    def output(self, x, s, p):
        out = super().output(x, s, p)
        return {**out, "y": out["y"] + p["offset"], "y_meas": out["y_meas"] + p["offset"]}

    def structure(self):
        return ("OffsetPlant", *super().structure())


def _check_offset(params, where):
    unknown = [k for k in params if k != "offset"]
    if unknown:
        raise ScenarioKeyError(f"{where}: unknown key {unknown[0]!r}; expected offset")
    v = params.get("offset", 0.0)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioTypeError(f"{where}.offset = {v!r}: expected a finite number")


def build_offset_plant(scenario) -> OffsetPlant:
    base = plant_kind("variable_gain").build(scenario)
    fields = {f: getattr(base, f) for f in base.__dataclass_fields__}
    return OffsetPlant(**fields, offset=float(scenario.plant.parameters.get("offset", 0.0)))


OFFSET_PLANT = register_plant(PlantKind("offset_plant", build_offset_plant, _check_offset,
                                        "the variable-gain plant plus an output offset (a plugin)"))

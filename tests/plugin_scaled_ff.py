"""A feedforward kind with its own TOML table, in one file (``--plugin tests.plugin_scaled_ff``).

    [method]
    feedforward = "scaled"
    [scaled_ff]
    gain = 0.9    # u_ff = gain * z^-d M^-1 [r]: the traditional inverse, scaled

A deliberately simple kind: gain = 1 is the built-in ``fixed`` bit for bit, so a test can check that the table
reaches the loop; the gain is a coefficient of the feedforward filter, so a sweep over ``scaled_ff.gain`` changes
the loop's parameters, not its structure.
"""

from __future__ import annotations

from dataclasses import dataclass

from toolbox.assembly.assemble import Parts
from toolbox.core.registry import FeedforwardKind, register_feedforward
from toolbox.core.schema import check_number
from toolbox.core.sections import key
from toolbox.parts.feedforward import FixedFeedforward


@dataclass(frozen=True)
class ScaledSettings:
    """``[scaled_ff]``: the factor on the fixed inverse."""

    gain: float = key(1.0, "the factor on the fixed inverse's u_ff, > 0")

    def __post_init__(self) -> None:
        check_number(self.gain, "scaled_ff.gain", positive=True)


def build_scaled(ctx) -> Parts:
    G, p = ctx.inverse()
    gain = ctx.scenario.scaled_ff.gain
    front = ctx.unit_gain()
    return Parts(FixedFeedforward(tf=G * gain if gain != 1.0 else G, index=p), front, ctx.dob(),
                 ("theta_m",) if front else ())


SCALED = register_feedforward(FeedforwardKind(
    "scaled", build_scaled, "the fixed inverse times [scaled_ff] gain (a plugin with its own table)",
    settings=ScaledSettings, table="scaled_ff"))

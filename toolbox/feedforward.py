"""Feedforward controllers F(z): the traditional fixed-model inverse (Solutions 1 and 2).

* Solution 1, eq. (4): ``F = P^-1`` when P is biproper (relative degree 0).
* Solution 2, eqs. (6)-(7): ``F = z^-d P^-1`` driven by the reference previewed
  ``d`` samples, ``u_ff(k) = (z^-d P^-1)[r](k + d)``, where d is the relative
  degree of P.  Solution 1 is the case d = 0, so one function serves both.

Both need the zeros of P strictly inside the unit circle: they become the poles
of F.  A zero on or outside the circle makes the exact inverse unstable; ZPETC
(Solution 3, eq. (8)) handles that case.  A zero close to the circle (the paper's
plant (36) has one at z = -0.99724) is cancelable but gives F a lightly damped,
sign-alternating mode that rings in u_ff at start-up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import control
import numpy as np

from .blocks import Block, LTIBlock
from .errors import ModelError, UnstableModelError
from .systems import coefficients, relative_degree, split_zeros

__all__ = ["INVERSES", "exact_inverse", "FixedFeedforward", "ZeroFeedforward"]

#: Inverse kinds a method may name (``fixed:exact``); ``exact`` is implemented here.
INVERSES = ("exact",)


def exact_inverse(model: control.TransferFunction, name: str = "model") -> tuple[control.TransferFunction, int]:
    """The preview inverse ``z^-d P^-1`` (eq. (7)) and its preview ``d``.

    Returns
    -------
    F : control.TransferFunction
        Biproper, with the zeros of ``model`` as poles.
    d : int
        Relative degree of ``model``: the number of samples of reference preview F needs.

    Raises
    ------
    UnstableModelError
        ``model`` has zeros on or outside the unit circle.
    """
    num, den = coefficients(model)
    if not np.any(num):
        raise ModelError(f"{name}: numerator is identically zero; a model with zero gain has no inverse")
    _, unc = split_zeros(model, 1.0)
    if unc.size:
        zs = ", ".join(f"{z:.6g}" for z in unc)
        raise UnstableModelError(
            f"{name}: zeros {zs} lie on or outside the unit circle, so the exact inverse z^-d P^-1 "
            "would be unstable; expected a minimum-phase model (use an approximate inverse such as ZPETC)"
        )
    d = relative_degree(model)
    F = control.tf(den, np.concatenate([num, np.zeros(d)]), model.dt)
    return F, d


@dataclass(frozen=True)
class FixedFeedforward(LTIBlock):
    """u_ff = (z^-d M^-1)[r](k + d): the traditional method of Fig. 1, with model M."""

    name: str = "feedforward"
    tf: control.TransferFunction = field(default=None, repr=False)  # type: ignore[assignment]
    input: str = "r_window"
    output_name: str = "u_ff"
    index: int = 0

    @classmethod
    def from_model(cls, model: control.TransferFunction, name: str = "model") -> FixedFeedforward:
        F, d = exact_inverse(model, name)
        return cls(tf=F, index=d)

    @property
    def preview(self) -> int:
        return self.index


@dataclass(frozen=True)
class ZeroFeedforward(Block):
    """No feedforward: u_ff = 0 (the 'without compensation' curves of Fig. 5)."""

    name: str = "feedforward"
    preview: int = 0

    def output(self, x, s, p):
        return {"u_ff": ca.SX(0.0)}

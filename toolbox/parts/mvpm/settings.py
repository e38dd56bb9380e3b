"""The ``[mvpm]`` settings table (:class:`~toolbox.parts.mvpm.settings.MVPMSettings`) and the numerator bases."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...core.schema import check_int, check_number, check_string, check_table
from ...core.sections import Section, key_rows, register_section
from ...errors import ScenarioKeyError, ScenarioTypeError

#: The unrolled active-set solve enumerates subsets of constraints: kept to n <= 3 parameters.
MAX_PARAMETERS = 3
#: Most active sets the unrolled solve may enumerate (its SX graph grows with their number).
MAX_ACTIVE_SETS = 2000
#: Feasibility tolerance of a candidate (constraints are normalised to unit scale).
FEAS_TOL = 1e-10


@dataclass(frozen=True)
class MVPMSettings:
    """The ``[mvpm]`` table.

    ``parameters``: names ``b0`` .. ``bm`` of the numerator coefficients of (35) that vary (default:
    all of them; at most :data:`MAX_PARAMETERS`).  ``bounds``: one ``[lo, hi]`` per parameter
    (default: ``[method] bounds`` for each).  ``basis``: ``"delta"`` (default) or ``"z"``
    (:class:`~toolbox.parts.mvpm.model.MultiParameterModel`).  ``window`` W >= 1 samples (default 10), ``rho`` > 0
    (relative,
    default 1e-2), ``zero_radius`` R in (0, 1), ``shape_rho`` >= 0: a relative weight on the spread of
    theta about its mean, s_W ``|theta - mean(theta)|^2``, a prior that the numerator keeps the
    model's shape unless the data says otherwise (default 0: none).

    The defaults were chosen on the ``multi_vpm`` study (RMS e after the switch, mvpm without the
    DOB, W in {10, 25, 50} x rho in {1e-3, 1e-2} x both bases): W = 10 is best or near it on every
    case (the window lags a varying theta: Fig. 5(b) 2.95e-4 at W = 10, 1.23e-3 at W = 50); the z
    basis is fragile where the coefficients nearly cancel (the lead plant, b_1 = -0.98 b_0: 1.5e-2 at
    rho = 1e-3, 3.7e-3 at 1e-2), the delta basis is not (2.3e-3 to 3.3e-3 over the grid) and matches
    the z basis on the paper's plant (Fig. 5(b), (e) within 1 %).
    """

    parameters: tuple[str, ...] | None = None
    bounds: tuple[tuple[float, float], ...] | None = None
    window: int = 10
    rho: float = 1e-2
    zero_radius: float = 0.999
    shape_rho: float = 0.0
    basis: str = "delta"

    def __post_init__(self) -> None:
        if self.parameters is not None:
            if not self.parameters or not all(isinstance(p, str) for p in self.parameters):
                raise ScenarioTypeError(f"mvpm.parameters = {self.parameters!r}: expected a non-empty list of "
                                        "names 'b0' .. 'bm'")
            if len(set(self.parameters)) != len(self.parameters):
                raise ScenarioKeyError(f"mvpm.parameters = {list(self.parameters)!r}: a parameter is named twice")
        if self.bounds is not None:
            for j, b in enumerate(self.bounds):
                if len(b) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in b):
                    raise ScenarioTypeError(f"mvpm.bounds[{j}] = {b!r}: expected [lo, hi]")
                lo, hi = float(b[0]), float(b[1])
                if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                    raise ScenarioTypeError(f"mvpm.bounds[{j}] = [{lo}, {hi}]: expected finite lo < hi")
        check_string(self.basis, "mvpm.basis", BASES)
        check_int(self.window, "mvpm.window", minimum=1)
        check_number(self.rho, "mvpm.rho", positive=True)   # > 0: the QP's strict convexity
        check_number(self.shape_rho, "mvpm.shape_rho", nonnegative=True)
        check_number(self.zero_radius, "mvpm.zero_radius", interval=(0.0, 1.0, "()"))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], where: str = "mvpm") -> MVPMSettings:
        t = dict(check_table(table, where, tuple(cls.__dataclass_fields__)))
        if "parameters" in t:
            if isinstance(t["parameters"], (str, bytes)) or not hasattr(t["parameters"], "__iter__"):
                raise ScenarioTypeError(f"{where}.parameters = {t['parameters']!r}: expected a list of names")
            t["parameters"] = tuple(t["parameters"])
        if "bounds" in t:
            b = t["bounds"]
            if isinstance(b, (str, bytes, Mapping)) or not hasattr(b, "__iter__"):
                raise ScenarioTypeError(f"{where}.bounds = {b!r}: expected a list of [lo, hi]")
            t["bounds"] = tuple(tuple(x) if hasattr(x, "__iter__") and not isinstance(x, (str, bytes)) else (x,)
                                for x in b)
        return cls(**t)

    def to_table(self) -> dict[str, Any]:
        out: dict[str, Any] = {"window": int(self.window), "rho": float(self.rho),
                               "zero_radius": float(self.zero_radius), "shape_rho": float(self.shape_rho),
                               "basis": self.basis}
        if self.parameters is not None:
            out["parameters"] = list(self.parameters)
        if self.bounds is not None:
            out["bounds"] = [list(b) for b in self.bounds]
        return out


#: Numerator bases: "z", B = sum_i beta_i z^(m-i) (beta_i = b_i, the coefficients of (35));
#: "delta", B = sum_i beta_i (z - 1)^(m-i) (beta_m = B(1) sets the DC gain).
BASES = ("z", "delta")


#: One line per key of ``[mvpm]`` (the schema reference).
MVPM_KEY_DOCS: dict[str, str] = {
    "parameters": "numerator coefficients b0 .. bm that vary (default: all, at most 3)",
    "bounds": "one [lo, hi] per parameter (default: [method] bounds each)",
    "window": "samples W of the least-squares window, >= 1", "rho": "relative weight on theta - theta(k-1), > 0",
    "zero_radius": "the model's zeros stay inside this radius, in (0, 1)",
    "shape_rho": "relative weight on the spread of theta about its mean, >= 0",
    "basis": f"numerator basis: {', '.join(BASES)}",
}
register_section(Section(
    "mvpm", lambda t, ctx: MVPMSettings.from_table({} if t is None else t),
    lambda s, wctx: None if s == MVPMSettings() else s.to_table(), "the multi-parameter VPM", order=90,
    keys=lambda: key_rows(MVPMSettings, docs=MVPM_KEY_DOCS)))

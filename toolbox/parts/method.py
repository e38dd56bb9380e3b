"""The ``[method]`` table: the scenario's own method, how theta is estimated, the filters; and ``[model]``, the
model the feedforward inverts.

``feedforward`` and ``dob`` make the scenario's own method name (``vpm+dob``...); the method grammar
(:mod:`toolbox.assembly.methods`) reads them.  Whether that name is one this version can run, and the models the
table implies (the filters' stability and DC gain), are checked by :func:`toolbox.assembly.validate.validate`,
not here: this table is data.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..core.filters import PAPER_Q, FilterSpec
from ..core.registry import ILC_FEEDFORWARD, estimator_names, feedforward_names
from ..core.schema import check_bool, check_number, check_string, check_table
from ..core.sections import KeyRow, ReadContext, Section, register_section
from ..core.systems import LTI_KEYS, LTI_TYPES, LTISpec
from ..errors import ScenarioKeyError, ScenarioTypeError
from .estimators import Bounds, identifications
from .feedforward import (
    DEFAULT_INVERSE_ORDER,
    DEFAULT_ZERO_RADIUS,
    INVERSE_ORDERS,
    INVERSES,
    Q_PLACEMENTS,
    FIRSettings,
)
from .vpm import BIAS_TERMS, DEFAULT_QS_INPUT, IDENTIFICATIONS, QS_INPUTS

__all__ = ["METHOD_KEYS", "MethodConfig", "read_method", "read_model"]

#: The keys of ``[method]``, with one line each (the schema reference).
METHOD_KEYS: dict[str, tuple[str, str, str]] = {
    "feedforward": ("str", "'fixed'", "none | fixed | vpm | mvpm | oracle | oracle_raw | invdyn | bf | ilc, or a "
                    "plugin's: F of the scenario's own method"),
    "inverse": ("str", "'exact'", f"the inverse in F: {', '.join(INVERSES)}"),
    "dob": ("bool", "false", "Fig. 3's disturbance observer"),
    "estimator": ("str", "none", "seek | closed_form | qp | rls, or a plugin's: how theta is sought"),
    "bounds": ("[lo, hi]", "none", "theta's bounds (Assumption 1), 0 < lo < hi; required with an estimator"),
    "qs_input": ("str", repr(DEFAULT_QS_INPUT), f"what drives the identification system QS: {', '.join(QS_INPUTS)}"),
    "q_filter": ("filter", "eq. (44)", "Q of (22): {num, den} or {kind = 'butterworth', order, cutoff_hz}"),
    "q_d_filter": ("filter", "eq. (44)", "Q_d of the DOB, as q_filter"),
    "q_on": ("str", "'theta'", f"where Q acts: {', '.join(Q_PLACEMENTS)}"),
    "inverse_order": ("str", repr(DEFAULT_INVERSE_ORDER), f"where 1/theta enters F: {', '.join(INVERSE_ORDERS)}"),
    "oracle_preview": ("int", "0", "samples ahead the oracle reads theta"),
    "zero_radius": ("float", repr(DEFAULT_ZERO_RADIUS), "zeros with |z| < radius are cancelable, in (0, 1]"),
    "fir": ("table", "(defaults)", "the optimal FIR inverse: taps, preview, w_max, w_min, grid, n_freq, u_max"),
    "identification": ("str", "'level'", f"what theta is fitted to: {', '.join(IDENTIFICATIONS)}"),
    "bias_terms": ("list of str", repr(list(BIAS_TERMS)), "the offsets fitted beside theta under bias"),
}


@dataclass(frozen=True)
class MethodConfig:
    """The ``[method]`` table: the scenario's own method, how theta is estimated, the filters.

    ``feedforward`` and ``dob`` make the default method name (``vpm+dob``...).
    ``estimator`` (seek | closed_form | qp | rls, or None) with ``bounds`` (Assumption 1)
    and ``qs_input`` (:mod:`toolbox.parts.vpm`).  ``q_filter`` (Q of (22)) and ``q_d_filter``
    (Q_d of Fig. 3) default to eq. (44); ``q_on`` puts Q on theta (default) or on u_ff;
    ``inverse_order`` is where 1/theta enters F and the DOB's Pv^-1 (:mod:`toolbox.parts.feedforward`);
    ``oracle_preview`` is how many samples ahead the ``oracle`` reads theta.
    """

    feedforward: str = "fixed"
    inverse: str = "exact"
    dob: bool = False
    estimator: str | None = None
    bounds: Bounds | None = None
    qs_input: str = DEFAULT_QS_INPUT
    q_filter: FilterSpec = PAPER_Q
    q_d_filter: FilterSpec = PAPER_Q
    q_on: str = "theta"
    inverse_order: str = DEFAULT_INVERSE_ORDER
    oracle_preview: int = 0
    zero_radius: float = DEFAULT_ZERO_RADIUS
    fir: FIRSettings = FIRSettings()
    identification: str = "level"
    bias_terms: tuple[str, ...] = BIAS_TERMS

    def __post_init__(self) -> None:
        bad = [t for t in self.bias_terms if t not in BIAS_TERMS]
        if bad or not self.bias_terms or len(set(self.bias_terms)) != len(self.bias_terms):
            raise ScenarioKeyError(f"method.bias_terms = {list(self.bias_terms)!r}: expected distinct entries of "
                                   f"{', '.join(BIAS_TERMS)}")
        if self.identification not in IDENTIFICATIONS:
            raise ScenarioKeyError(f"method.identification = {self.identification!r}: expected one of "
                                   f"{', '.join(IDENTIFICATIONS)}")
        if self.estimator in estimator_names() and self.identification not in identifications(self.estimator):
            able = [n for n in estimator_names() if self.identification in identifications(n)]
            raise ScenarioKeyError(f"method.identification = {self.identification!r}: estimator = {self.estimator!r} "
                                   f"does not run it; the estimators that do: {', '.join(able) or 'none registered'}")
        if self.inverse not in INVERSES:
            raise ScenarioKeyError(f"method.inverse = {self.inverse!r}: expected one of {', '.join(INVERSES)}")
        if not (isinstance(self.zero_radius, (int, float)) and not isinstance(self.zero_radius, bool)
                and 0 < self.zero_radius <= 1.0):
            raise ScenarioTypeError(f"method.zero_radius = {self.zero_radius!r}: expected a number in (0, 1]")
        if self.estimator is not None:
            if self.estimator not in estimator_names():
                raise ScenarioKeyError(
                    f"method.estimator = {self.estimator!r}: expected one of {', '.join(estimator_names())}")
            if self.bounds is None:
                raise ScenarioKeyError("method: an estimator needs bounds = [lo, hi] (Assumption 1)")
        if self.qs_input not in QS_INPUTS:
            raise ScenarioKeyError(f"method.qs_input = {self.qs_input!r}: expected one of {', '.join(QS_INPUTS)}")
        if self.q_on not in Q_PLACEMENTS:
            raise ScenarioKeyError(f"method.q_on = {self.q_on!r}: expected one of {', '.join(Q_PLACEMENTS)}")
        if self.fir.w_max is not None and self.fir.w_min is not None and not self.fir.w_min < self.fir.w_max:
            raise ScenarioTypeError(f"method.fir.w_min = {self.fir.w_min!r}: expected < w_max = {self.fir.w_max!r}")
        if self.inverse_order not in INVERSE_ORDERS:
            raise ScenarioKeyError(
                f"method.inverse_order = {self.inverse_order!r}: expected one of {', '.join(INVERSE_ORDERS)}")
        if isinstance(self.oracle_preview, bool) or not isinstance(self.oracle_preview, int) or self.oracle_preview < 0:
            raise ScenarioTypeError(f"method.oracle_preview = {self.oracle_preview!r}: expected an integer >= 0")

    @property
    def method_name(self) -> str:
        return self.feedforward + ("+dob" if self.dob else "")

    def to_table(self) -> dict[str, Any]:
        out: dict[str, Any] = {"feedforward": self.feedforward, "inverse": self.inverse, "dob": self.dob}
        if self.estimator is not None:
            out["estimator"] = self.estimator
        if self.bounds is not None:
            out["bounds"] = [self.bounds.lo, self.bounds.hi]
        out.update({"qs_input": self.qs_input, "q_filter": self.q_filter.to_table(),
                    "q_d_filter": self.q_d_filter.to_table(), "q_on": self.q_on,
                    "inverse_order": self.inverse_order, "oracle_preview": self.oracle_preview,
                    "zero_radius": self.zero_radius, "fir": self.fir.to_table()})
        if self.identification != "level":   # written only when set: the hashes of earlier scenarios hold
            out["identification"] = self.identification
        if tuple(self.bias_terms) != BIAS_TERMS:
            out["bias_terms"] = list(self.bias_terms)
        return out


def _string_list(v: Any, where: str) -> list:
    if isinstance(v, (str, bytes)) or not isinstance(v, (list, tuple)):
        raise ScenarioTypeError(f"{where} = {v!r}: expected a list of names")
    return list(v)


def read_method(table: Any, ctx: ReadContext) -> MethodConfig:
    """The ``[method]`` table, keys and values checked (the models they imply: the validation step)."""
    mt = check_table({} if table is None else table, "method")
    check_table(mt, "method", tuple(METHOD_KEYS))
    est = mt.get("estimator")
    if est is not None:
        est = check_string(est, "method.estimator", estimator_names())
    bounds = None
    if "bounds" in mt:
        b = mt["bounds"]
        if isinstance(b, (str, bytes, dict)) or not hasattr(b, "__len__") or len(b) != 2:
            raise ScenarioTypeError(f"method.bounds: expected [lo, hi], got {b!r}")
        bounds = Bounds(check_number(b[0], "method.bounds[0]"), check_number(b[1], "method.bounds[1]"))
    filters = {key: FilterSpec.from_table(mt[key], f"method.{key}") for key in ("q_filter", "q_d_filter") if key in mt}
    return MethodConfig(
        check_string(mt.get("feedforward", "fixed"), "method.feedforward", (*feedforward_names(), ILC_FEEDFORWARD)),
        check_string(mt.get("inverse", "exact"), "method.inverse", INVERSES), check_bool(mt.get("dob", False),
                                                                                         "method.dob"),
        est, bounds, check_string(mt.get("qs_input", DEFAULT_QS_INPUT), "method.qs_input", QS_INPUTS), **filters,
        q_on=check_string(mt.get("q_on", "theta"), "method.q_on", Q_PLACEMENTS),
        inverse_order=check_string(mt.get("inverse_order", DEFAULT_INVERSE_ORDER), "method.inverse_order",
                                   INVERSE_ORDERS),
        oracle_preview=mt.get("oracle_preview", 0),
        zero_radius=check_number(mt.get("zero_radius", DEFAULT_ZERO_RADIUS), "method.zero_radius"),
        fir=FIRSettings.from_table(mt.get("fir", {})),
        identification=check_string(mt.get("identification", "level"), "method.identification", IDENTIFICATIONS),
        bias_terms=tuple(check_string(t, "method.bias_terms[]", BIAS_TERMS)
                         for t in _string_list(mt.get("bias_terms", list(BIAS_TERMS)), "method.bias_terms")))


def read_model(table: Any, ctx: ReadContext) -> LTISpec | None:
    """``[model]``: the model the feedforward inverts (default: the nominal plant P)."""
    if table is None:
        return None
    m = {"tf": table} if isinstance(table, LTI_TYPES) else check_table(table, "model")
    check_table(m, "model", LTI_KEYS)
    return LTISpec.read(m, "model", ctx.Ts)


register_section(Section("model", read_model, lambda m, wctx: None if m is None else m.to_table(),
                         "the model the feedforward inverts (default: the nominal plant)", order=20,
                         keys=LTISpec.key_rows))
register_section(Section("method", read_method, lambda m, wctx: m.to_table(),
                         "the scenario's own method, the estimation of theta, the filters", order=60,
                         keys=lambda: [KeyRow(k, *v) for k, v in METHOD_KEYS.items()]))

"""Method names: ``FF[:INVERSE][+dob]``.

``FF`` is the feedforward: ``none``; ``fixed``, the traditional fixed-model inverse
(Fig. 1); ``vpm``, F(z, theta) with the estimated theta (Fig. 3); ``mvpm``, the multi-parameter
VPM (:mod:`toolbox.parts.mvpm`: a gain per numerator coefficient, its own time-varying exact inverse);
and two *references* that read the true theta, which no controller has:

``oracle``
    F(z, theta) and the DOB with theta_m = Q[clip(theta, lo, hi)]: the true theta clipped to
    ``[method] bounds`` and filtered by the same Q as the VPM's estimate, i.e. what a perfect
    estimator would feed the same loop.
``oracle_raw``
    theta_m = theta, unclipped and unfiltered.

Neither is a bound on what an estimator can reach: Q lags theta (on Fig. 5(b) without the DOB,
``oracle_raw`` 4.75e-5 against ``oracle`` 8.11e-5), ``oracle_raw`` may leave the bounds (Fig.
5(c): theta = 0.6), and where the model is wrong the true theta is not the best gain (Fig. 5(e):
``oracle`` 4.4e-2 without the DOB, every estimator about 1.9e-2).

The kinds are declared in :mod:`toolbox.assembly.assemble` and registered in :mod:`toolbox.core.registry` (plugins
add theirs); this module is the grammar, the one place that reads the word ``ilc``.
``INVERSE`` is the inverse it uses (exact | zpetc | zmetc | npz_ignore | fir),
``+dob`` adds the disturbance observer of Fig. 3 (built on Pv = theta_m P).  ILC
(:mod:`toolbox.parts.ilc`): ``ilc:LAW`` learns from zero, ``FF[...]+ilc[:LAW]`` on top of FF, LAW in
inverse | ptype | norm_optimal (default: the scenario's ``[ilc] law``), which learn an input signal, or
``bf``, which learns the parameters of the ``bf`` feedforward (``bf+ilc:bf``, ``bf+dob+ilc:bf``; ``bf+ilc:LAW``
with a signal law is lifted ILC on top of bf).  Without
``:INVERSE`` the scenario's ``[method] inverse`` applies.  The name as written is the key
of the method in ``metrics.json`` and in the columns of ``timeseries.csv``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..core.registry import ILC_FEEDFORWARD, FeedforwardKind, feedforward_kind, feedforward_names
from ..errors import MethodError
from ..parts.feedforward import INVERSES
from ..parts.ilc import ILC_LAWS, PARAMETER_LAWS

# FEEDFORWARDS and IMPLEMENTED_FEEDFORWARDS are computed by the module's __getattr__
__all__ = ["FEEDFORWARDS", "IMPLEMENTED_FEEDFORWARDS", "ILC", "Method", "parse_method", "parse_methods",  # noqa: F822
           "scenario_method_name"]

#: The grammar's own word for learning from zero (``ilc:LAW``); not a feedforward kind.
ILC = ILC_FEEDFORWARD   # the grammar keeps this name (toolbox.core.registry.RESERVED)
_GRAMMAR = re.compile(r"^(?P<ff>[a-z][a-z0-9_]*)(?::(?P<inv>[a-z_]+))?(?P<dob>\+dob)?"
                      r"(?P<ilc>\+ilc(?::(?P<law>[a-z_]+))?)?$")


def __getattr__(name: str):
    # computed at each access: the registered kinds, plugins included
    if name in ("FEEDFORWARDS", "IMPLEMENTED_FEEDFORWARDS"):
        return (*feedforward_names(), ILC)
    if name == "ORACLES":  # deprecated: ask the kind (FeedforwardKind.reads_true_theta)
        return tuple(n for n in feedforward_names() if feedforward_kind(n).reads_true_theta)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class Method:
    """A parsed method name.  ``ilc``: None (no ILC), "" (the scenario's ``[ilc] law``) or a law."""

    feedforward: str
    inverse: str | None = None
    dob: bool = False
    ilc: str | None = None

    @property
    def name(self) -> str:
        if self.feedforward == ILC:
            return ILC + (f":{self.ilc}" if self.ilc else "") + ("+dob" if self.dob else "")
        out = self.feedforward + (f":{self.inverse}" if self.inverse else "") + ("+dob" if self.dob else "")
        if self.ilc is not None:
            out += "+ilc" + (f":{self.ilc}" if self.ilc else "")
        return out

    @property
    def kind(self) -> FeedforwardKind:
        """The registered kind of the loop each trial runs (ILC from zero: ``none``)."""
        return feedforward_kind(self.without_ilc().feedforward)

    def without_ilc(self) -> Method:
        """The loop each ILC trial runs (ILC from zero: no other feedforward)."""
        if self.feedforward == ILC:
            return Method("none", None, self.dob)
        return Method(self.feedforward, self.inverse, self.dob)

    def __str__(self) -> str:
        return self.name


def parse_method(text: str) -> Method:
    """Parse and check one method name; raises :class:`MethodError` naming what is wrong."""
    names = (*feedforward_names(), ILC)
    if not isinstance(text, str):
        raise MethodError(f"method {text!r}: expected a string like 'fixed' or 'vpm+dob'")
    m = _GRAMMAR.match(text.strip())
    if not m:
        raise MethodError(
            f"method {text!r}: expected FF[:INVERSE][+dob] with FF one of {', '.join(names)}"
        )
    ff, inv, dob = m.group("ff"), m.group("inv"), bool(m.group("dob"))
    ilc = None
    if m.group("ilc"):
        if ff == ILC:
            raise MethodError(f"method {text!r}: 'ilc' already names the learning; write ilc:LAW or FF+ilc")
        ilc = m.group("law") or ""
    if ff == ILC:
        ilc, inv = inv or "", None
    if ilc and ilc not in ILC_LAWS:
        raise MethodError(f"method {text!r}: unknown ILC law {ilc!r}; expected one of {', '.join(ILC_LAWS)}")
    if ff not in names:
        raise MethodError(f"method {text!r}: unknown feedforward {ff!r}; expected one of {', '.join(names)}")
    if ilc in PARAMETER_LAWS and ff != PARAMETER_LAWS[ilc]:
        raise MethodError(f"method {text!r}: the ILC law {ilc!r} learns the parameters of the "
                          f"{PARAMETER_LAWS[ilc]!r} feedforward; write {PARAMETER_LAWS[ilc]}[+dob]+ilc:{ilc}")
    if inv is not None:
        kind = feedforward_kind(ff)
        if not kind.takes_inverse:
            raise MethodError(f"method {text!r}: feedforward {ff!r} takes no inverse")
        if inv not in INVERSES:
            raise MethodError(f"method {text!r}: unknown inverse {inv!r}; expected one of {', '.join(INVERSES)}")
        if kind.inverses is not None and inv not in kind.inverses:
            raise MethodError(f"method {text!r}: " + (kind.inverse_hint or f"feedforward {ff!r} takes only the "
                              f"inverse(s) {', '.join(kind.inverses)}"))
    return Method(ff, inv, dob, ilc)


def scenario_method_name(feedforward: str, inverse: str) -> str:
    """The method a scenario's ``[method] feedforward`` and ``inverse`` make (a kind that takes no inverse
    ignores it), for validation when the file is read."""
    if feedforward != ILC and not feedforward_kind(feedforward).takes_inverse:
        return feedforward
    return f"{feedforward}:{inverse}"


def parse_methods(text: str) -> list[Method]:
    """Parse a comma-separated list (the CLI's ``--methods``); duplicates are an error."""
    items = [t.strip() for t in str(text).split(",")]
    if not all(items):
        raise MethodError(f"--methods {text!r}: expected a comma-separated list of method names without empty entries")
    methods = [parse_method(t) for t in items]
    names = [m.name for m in methods]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise MethodError(f"--methods {text!r}: method {dup[0]!r} given twice")
    return methods

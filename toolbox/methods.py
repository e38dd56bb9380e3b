"""Method names: ``FF[:INVERSE][+dob]``.

``FF`` is the feedforward: ``none``; ``fixed``, the traditional fixed-model inverse
(Fig. 1); ``vpm``, F(z, theta) with the estimated theta (Fig. 3); ``mvpm``, the multi-parameter
VPM (:mod:`toolbox.mvpm`: a gain per numerator coefficient, its own time-varying exact inverse);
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
``INVERSE`` is the inverse it uses (exact | zpetc | zmetc | npz_ignore | fir),
``+dob`` adds the disturbance observer of Fig. 3 (built on Pv = theta_m P).  ILC
(:mod:`toolbox.ilc`): ``ilc:LAW`` learns from zero, ``FF[...]+ilc[:LAW]`` on top of FF, LAW in
inverse | ptype | norm_optimal (default: the scenario's ``[ilc] law``).  Without
``:INVERSE`` the scenario's ``[method] inverse`` applies.  The name as written is the key
of the method in ``metrics.json`` and in the columns of ``timeseries.csv``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .errors import MethodError
from .feedforward import INVERSES

__all__ = ["FEEDFORWARDS", "IMPLEMENTED_FEEDFORWARDS", "ORACLES", "Method", "parse_method", "parse_methods"]

#: Every feedforward the grammar knows (later issues implement the rest).
FEEDFORWARDS = ("none", "fixed", "vpm", "mvpm", "oracle", "oracle_raw", "ilc")
#: The feedforwards this version can run.
IMPLEMENTED_FEEDFORWARDS = FEEDFORWARDS
#: The references that read the true theta (module docstring).
ORACLES = ("oracle", "oracle_raw")
ILC_LAWS = ("inverse", "ptype", "norm_optimal")
_GRAMMAR = re.compile(r"^(?P<ff>[a-z_]+)(?::(?P<inv>[a-z_]+))?(?P<dob>\+dob)?(?P<ilc>\+ilc(?::(?P<law>[a-z_]+))?)?$")


@dataclass(frozen=True)
class Method:
    """A parsed method name.  ``ilc``: None (no ILC), "" (the scenario's ``[ilc] law``) or a law."""

    feedforward: str
    inverse: str | None = None
    dob: bool = False
    ilc: str | None = None

    @property
    def name(self) -> str:
        if self.feedforward == "ilc":
            return "ilc" + (f":{self.ilc}" if self.ilc else "") + ("+dob" if self.dob else "")
        out = self.feedforward + (f":{self.inverse}" if self.inverse else "") + ("+dob" if self.dob else "")
        if self.ilc is not None:
            out += "+ilc" + (f":{self.ilc}" if self.ilc else "")
        return out

    def without_ilc(self) -> Method:
        """The loop each ILC trial runs (ILC from zero: no other feedforward)."""
        if self.feedforward == "ilc":
            return Method("none", None, self.dob)
        return Method(self.feedforward, self.inverse, self.dob)

    def __str__(self) -> str:
        return self.name


def parse_method(text: str) -> Method:
    """Parse and check one method name; raises :class:`MethodError` naming what is wrong."""
    if not isinstance(text, str):
        raise MethodError(f"method {text!r}: expected a string like 'fixed' or 'vpm+dob'")
    m = _GRAMMAR.match(text.strip())
    if not m:
        raise MethodError(
            f"method {text!r}: expected FF[:INVERSE][+dob] with FF one of {', '.join(FEEDFORWARDS)}"
        )
    ff, inv, dob = m.group("ff"), m.group("inv"), bool(m.group("dob"))
    ilc = None
    if m.group("ilc"):
        if ff == "ilc":
            raise MethodError(f"method {text!r}: 'ilc' already names the learning; write ilc:LAW or FF+ilc")
        ilc = m.group("law") or ""
    if ff == "ilc":
        ilc, inv = inv or "", None
    if ilc and ilc not in ILC_LAWS:
        raise MethodError(f"method {text!r}: unknown ILC law {ilc!r}; expected one of {', '.join(ILC_LAWS)}")
    if ff not in FEEDFORWARDS:
        raise MethodError(f"method {text!r}: unknown feedforward {ff!r}; expected one of {', '.join(FEEDFORWARDS)}")
    if ff not in IMPLEMENTED_FEEDFORWARDS:
        raise MethodError(
            f"method {text!r}: feedforward {ff!r} is not implemented in this version; "
            f"available: {', '.join(IMPLEMENTED_FEEDFORWARDS)}"
        )
    if inv is not None:
        if ff == "none":
            raise MethodError(f"method {text!r}: feedforward 'none' takes no inverse")
        if inv not in INVERSES:
            raise MethodError(f"method {text!r}: unknown inverse {inv!r}; expected one of {', '.join(INVERSES)}")
        if ff == "mvpm" and inv != "exact":
            raise MethodError(f"method {text!r}: mvpm inverts Pv(z, theta) exactly, its zeros kept inside [mvpm] "
                              "zero_radius; it takes no approximate inverse")
    return Method(ff, inv, dob, ilc)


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

"""Method names: ``FF[:INVERSE][+dob]``.

``FF`` is the feedforward: ``none``; ``fixed``, the traditional fixed-model inverse
(Fig. 1); ``vpm``, F(z, theta) with the estimated theta (Fig. 3); ``oracle``, F(z, theta)
with the true theta (the bound any estimator can reach); ``mvpm`` (a multi-parameter
VPM, not yet implemented).  ``INVERSE`` is the inverse it uses (exact | zpetc | zmetc | npz_ignore),
``+dob`` adds the disturbance observer of Fig. 3 (built on Pv = theta_m P).  Without
``:INVERSE`` the scenario's ``[method] inverse`` applies.  The name as written is the key
of the method in ``metrics.json`` and in the columns of ``timeseries.csv``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .errors import MethodError
from .feedforward import INVERSES

__all__ = ["FEEDFORWARDS", "IMPLEMENTED_FEEDFORWARDS", "Method", "parse_method", "parse_methods"]

#: Every feedforward the grammar knows (later issues implement the rest).
FEEDFORWARDS = ("none", "fixed", "vpm", "mvpm", "oracle")
#: The feedforwards this version can run.
IMPLEMENTED_FEEDFORWARDS = ("none", "fixed", "vpm", "oracle")
_GRAMMAR = re.compile(r"^(?P<ff>[a-z_]+)(?::(?P<inv>[a-z_]+))?(?P<dob>\+dob)?$")


@dataclass(frozen=True)
class Method:
    """A parsed method name."""

    feedforward: str
    inverse: str | None = None
    dob: bool = False

    @property
    def name(self) -> str:
        return self.feedforward + (f":{self.inverse}" if self.inverse else "") + ("+dob" if self.dob else "")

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
    return Method(ff, inv, dob)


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

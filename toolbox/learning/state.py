"""The learner's state between trials: what :func:`toolbox.learn` carries from one log to the next.

A folder of plain files, no pickle: ``state.json`` (the format's version, the scenario's hash, the law and its
``[ilc]`` settings, N and Ts, the DOB flag, the trial count, and each array's SHA-256) and one ``.npy`` per
array (``numpy.save`` / ``numpy.load`` with ``allow_pickle=False``): ``u_ff.npy`` (the feedforward learned for
the next trial, the warm start of a solver), ``e.npy`` (the last trial's error), and for law ``bf``
``theta_ff.npy``, for law ``nlp`` IPOPT's last primal point and multipliers (``nlp_x``, ``nlp_lam_g``,
``nlp_lam_x``: the warm start of the next solve).  A state is refused (:class:`StateError`, naming what
differs) when it belongs to another scenario, law, setting, length or Ts, when a file is missing, or when an
array's bytes do not hash to what ``state.json`` recorded.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core import jsonio
from ..errors import ScenarioError

__all__ = ["STATE_VERSION", "LearnState", "StateError", "read_state", "write_state"]

#: The format version of the learner's state file; a file of another version is refused.
STATE_VERSION = 1
_ARRAYS = ("u_ff", "e", "theta_ff", "nlp_x", "nlp_lam_g", "nlp_lam_x")


class StateError(ScenarioError):
    """A learner's state folder that does not belong to this learning (or is damaged)."""


@dataclass(frozen=True, eq=False)
class LearnState:
    """The learner's memory (module docstring)."""

    scenario_hash: str
    law: str
    settings: dict[str, Any]
    N: int
    Ts: float
    dob: bool
    trial: int = 0                                           # logs learned from so far
    u_ff: np.ndarray | None = field(default=None, repr=False)
    e: np.ndarray | None = field(default=None, repr=False)
    theta_ff: np.ndarray | None = field(default=None, repr=False)
    terms: tuple[str, ...] = ()                              # law bf: the names of theta_ff's gains
    nlp_x: np.ndarray | None = field(default=None, repr=False)       # law nlp: IPOPT's last primal point
    nlp_lam_g: np.ndarray | None = field(default=None, repr=False)   # ... and its multipliers (the warm start)
    nlp_lam_x: np.ndarray | None = field(default=None, repr=False)

    def check(self, scenario_hash: str, law: str, settings: dict[str, Any], N: int, Ts: float, dob: bool,
              where: str = "state") -> None:
        """Refuse (StateError) a state of another learning, naming the first field that differs."""
        # the hash covers the duration (the log's), so the length is named before it
        mine = {"law": self.law, "N": self.N, "Ts": self.Ts, "dob": self.dob, "settings": self.settings,
                "scenario": self.scenario_hash}
        theirs = {"scenario": scenario_hash, "law": law, "settings": settings, "N": N, "Ts": Ts, "dob": dob}
        for k, v in mine.items():
            if _jsonable(v) != _jsonable(theirs[k]):
                what = {"scenario": "scenario hash", "N": "log length N", "dob": "DOB flag"}.get(k, k)
                raise StateError(f"{where}: a state of another learning: its {what} is {v!r}, this one's "
                                 f"{theirs[k]!r}; expected the state the previous learn of this scenario and law "
                                 "wrote (or none, to start afresh)")


def _jsonable(v: Any) -> Any:
    return json.loads(jsonio.dumps(v, sort_keys=True, default=str))


def _sha(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, "<f8").tobytes()).hexdigest()


def write_state(directory: str | Path, state: LearnState) -> Path:
    """``directory/state.json`` and its arrays; returns the folder."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for name in _ARRAYS:
        a = getattr(state, name)
        if a is not None:
            a = np.ascontiguousarray(a, "<f8")
            np.save(d / f"{name}.npy", a, allow_pickle=False)
            arrays[name] = _sha(a)
    doc = {"version": STATE_VERSION, "scenario_hash": state.scenario_hash, "law": state.law,
           "settings": state.settings, "N": state.N, "Ts": state.Ts, "dob": state.dob, "trial": state.trial,
           "terms": list(state.terms), "arrays": arrays}
    (d / "state.json").write_text(jsonio.dumps(doc, indent=2, sort_keys=True, default=str) + "\n")
    return d


def read_state(directory: str | Path) -> LearnState:
    """The state in ``directory`` (module docstring); StateError for a missing or damaged one."""
    d = Path(directory)
    where = f"state {str(d)!r}"
    path = d / "state.json"
    if not path.is_file():
        raise StateError(f"{where}: no state.json; expected the state folder a previous learn wrote (DIR/state)")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StateError(f"{where}: state.json is not JSON ({type(exc).__name__})") from None
    keys = ("version", "scenario_hash", "law", "settings", "N", "Ts", "dob", "trial", "arrays")
    missing = [k for k in keys if k not in doc] if isinstance(doc, dict) else list(keys)
    if missing:
        raise StateError(f"{where}: state.json lacks {', '.join(missing)}")
    if doc["version"] != STATE_VERSION:
        raise StateError(f"{where}: state format version {doc['version']!r}; this toolbox reads {STATE_VERSION}")
    arrays = {}
    for name, sha in dict(doc["arrays"]).items():
        if name not in _ARRAYS:
            raise StateError(f"{where}: unknown array {name!r}; expected some of {', '.join(_ARRAYS)}")
        f = d / f"{name}.npy"
        if not f.is_file():
            raise StateError(f"{where}: {f.name} is missing (state.json records it)")
        try:
            a = np.load(f, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise StateError(f"{where}: {f.name} is not a numpy array file ({exc})") from None
        if a.dtype != np.float64 or _sha(a) != sha:
            raise StateError(f"{where}: {f.name} does not hash to what state.json records (changed or damaged)")
        arrays[name] = a
    return LearnState(scenario_hash=str(doc["scenario_hash"]), law=str(doc["law"]), settings=doc["settings"],
                      N=int(doc["N"]), Ts=float(doc["Ts"]), dob=bool(doc["dob"]), trial=int(doc["trial"]),
                      terms=tuple(doc.get("terms", ())), **arrays)

"""``[ilc.nlp]``: the settings of the ILC law ``nlp`` (the law itself: :mod:`toolbox.run.nlp_ilc`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..core.schema import check_int, check_number, check_string, check_table
from ..errors import ScenarioTypeError

__all__ = ["NLPSettings", "NLP_CORRECTIONS", "NLP_FIRST", "NLP_SCALINGS"]

#: How the nlp law corrects its nominal model from the measured trial (:class:`NLPSettings`).
NLP_CORRECTIONS = ("output", "input", "none")
#: What the law nlp applies in the first trial: nothing (u_ff = 0, as the other laws), or its plan on the nominal
#: model (the control step with no correction; gILC's first trial).
NLP_FIRST = ("zero", "plan")
#: How the law nlp scales its objective (:mod:`toolbox.run.nlp_ilc`, "the objective's scale").
NLP_SCALINGS = ("error_norm", "gradient")


def _freeze(table: Any) -> tuple:
    """A table as nested sorted (key, value) pairs (hashable, for the frozen settings)."""
    return tuple(sorted((k, _freeze(v) if isinstance(v, dict) else v) for k, v in table.items()))


def _thaw(pairs: tuple) -> dict[str, Any]:
    return {k: _thaw(v) if isinstance(v, tuple) else v for k, v in pairs}


@dataclass(frozen=True)
class NLPSettings:
    """``[ilc.nlp]``: the optimisation-based law ``nlp`` (:mod:`toolbox.run.nlp_ilc` states the two problems).

    ``weight_dt`` and ``weight_s`` are relative to s = max_w ``|T(e^jw)|^2`` of the model's process sensitivity (the
    lifted law's ``||T_lift||^2`` for long trials), so that they mean the same on any plant scale; ``relative =
    false`` takes them as they are."""

    weight_e: float = 1.0           # W_e on r - y_model
    weight_dt: float = 1e-3         # the trial-to-trial step ||u_ff - u_ff,prev||^2
    weight_s: float = 0.0           # the smoothness ||D u_ff||^2, D the first difference
    relative: bool = True
    correction: str = "output"      # alpha added to the model's measured output ("input": to its input); "none"
    regularization: float = 0.0     # lambda of ||D alpha||^2 in the correction's least squares
    first: str = "zero"             # the first trial's input: zero, or "plan" (the control step on the model)
    model_params: tuple = ()        # [ilc.nlp.model_params]: the model's [plant.params] entries that differ
    scaling: str = "error_norm"     # the objective times 1 / ||e_j||^2, or "gradient": 50 / (w_e max|e_j|)
    tol: float = 1e-8               # IPOPT's tol
    max_iter: int = 1000             # the first trial of a saturating EMPS move took 211
    jit: bool = False               # IPOPT's functions as generated C (a compile of ~30 s at N = 10^4, then ~2x)

    KEY_DOCS = {"weight_e": "W_e on r - y_model", "weight_dt": "weight of ||u_ff - u_ff,prev||^2 (relative to "
                "max |T|^2 unless relative = false)", "weight_s": "weight of ||D u_ff||^2 (relative likewise)",
                "relative": "weight_dt and weight_s relative to max_w |T|^2 of the model",
                "correction": f"the model correction: {', '.join(NLP_CORRECTIONS)} (additive on the model's output "
                "or input)",
                "first": f"the first trial's input: {', '.join(NLP_FIRST)} (plan: the control step on the uncorrected "
                "model; ilc:nlp only)",
                "scaling": "the objective's scale: error_norm (1 / ||e_j||^2) or gradient (its gradient peaks at "
                "IPOPT's 100: tol means the same at any N; slower on saturating moves)",
                "model_params": "a table of the model's [plant.params] entries that differ from the plant's (an ODE "
                "plant; nested tables such as parameters merge key by key)",
                "regularization": "lambda of ||D alpha||^2 in the correction's least squares, >= 0",
                "tol": "IPOPT's tol, > 0", "max_iter": "IPOPT's max_iter, >= 1",
                "jit": "IPOPT's functions compiled as C (slow build, faster solves)"}

    def __post_init__(self) -> None:
        for name in ("weight_e", "weight_dt", "weight_s", "regularization"):
            check_number(getattr(self, name), f"ilc.nlp.{name}", nonnegative=True)
        check_number(self.tol, "ilc.nlp.tol", positive=True)
        check_int(self.max_iter, "ilc.nlp.max_iter", minimum=1)
        check_string(self.correction, "ilc.nlp.correction", NLP_CORRECTIONS)
        check_string(self.first, "ilc.nlp.first", NLP_FIRST)
        check_string(self.scaling, "ilc.nlp.scaling", NLP_SCALINGS)
        if not isinstance(self.model_params, tuple):
            raise ScenarioTypeError(f"ilc.nlp.model_params = {self.model_params!r}: expected a table")
        for name in ("relative", "jit"):
            if not isinstance(getattr(self, name), bool):
                raise ScenarioTypeError(f"ilc.nlp.{name} = {getattr(self, name)!r}: expected true or false")
        if self.weight_e == 0:
            raise ScenarioTypeError("ilc.nlp.weight_e = 0: the law would ignore the error; expected a number > 0")

    @classmethod
    def from_table(cls, table: Any) -> NLPSettings:
        vals = dict(check_table(table, "ilc.nlp", tuple(f for f in cls.__dataclass_fields__)))
        if "model_params" in vals:
            mp = vals["model_params"]
            if not isinstance(mp, dict):
                raise ScenarioTypeError(f"ilc.nlp.model_params = {mp!r}: expected a table of [plant.params] entries")
            vals["model_params"] = _freeze(mp)
        return cls(**vals)

    @property
    def model_table(self) -> dict[str, Any]:
        """``model_params`` as the table it was read from."""
        return _thaw(self.model_params)

    def to_table(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        # the keys added after the first release are written where set (older files keep their hashes)
        for k, default in (("first", "zero"), ("model_params", ()), ("scaling", "error_norm")):
            if out[k] == default:
                del out[k]
        if "model_params" in out:
            out["model_params"] = self.model_table
        return out

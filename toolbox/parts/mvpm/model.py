"""The multi-parameter model: the numerator basis, the varying coefficients, the box, the zeros."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np

from ...core.systems import DirectForm, coefficients, relative_degree
from ...errors import ModelError, ScenarioKeyError, ScenarioTypeError
from .settings import MAX_ACTIVE_SETS, MAX_PARAMETERS, MVPMSettings


def basis_matrix(basis: str, m: int) -> np.ndarray:
    """Q with Q[l, i] = the coefficient of z^(m-l) in the i-th basis polynomial (z^(m-i) or (z - 1)^(m-i))."""
    Q = np.zeros((m + 1, m + 1))
    for i in range(m + 1):
        poly = np.poly(np.ones(m - i)) if basis == "delta" else np.eye(m - i + 1)[0]
        Q[i:, i] = poly
    return Q


@dataclass(frozen=True)
class MultiParameterModel:
    """The model P, the numerator basis, which basis coefficients vary, and the box.

    B(z) = sum_i g_i beta_i q_i(z) with q_i = z^(m-i) (``basis = "z"``: beta_i = b_i, names ``b0`` ..
    ``bm``) or (z - 1)^(m-i) (``"delta"``: names ``beta0`` .. ``betam``), g_i = theta_j for the j-th
    chosen coefficient and 1 otherwise.  Built by :meth:`from_settings`, which validates the names
    against P's numerator and the box against the zero-radius constraint at theta = 1.
    """

    model: control.TransferFunction = field(repr=False)
    names: tuple[str, ...]
    index: tuple[int, ...]         # basis index i of each parameter
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    zero_radius: float
    basis: str = "z"

    @classmethod
    def from_settings(cls, model: control.TransferFunction, settings: MVPMSettings,
                      default_bounds=None) -> MultiParameterModel:
        num, den = coefficients(model)
        d = relative_degree(model)
        if d < 1:
            raise ModelError(f"mvpm: the model must be strictly proper (relative degree {d}); phi(k) must not "
                             "depend on u(k)")
        m = num.size - 1
        prefix = "b" if settings.basis == "z" else "beta"
        all_names = tuple(f"{prefix}{i}" for i in range(m + 1))
        names = settings.parameters if settings.parameters is not None else all_names
        for nm in names:
            if nm not in all_names:
                what = "b0 z^m + ... + bm" if settings.basis == "z" else "beta0 (z-1)^m + ... + betam"
                raise ScenarioKeyError(f"mvpm.parameters: {nm!r} is not a numerator coefficient of the model in "
                                       f"basis {settings.basis!r} ({what} with m = {m}); expected names in "
                                       f"{', '.join(all_names)} (the denominator is fixed)")
        if len(names) > MAX_PARAMETERS:
            raise ScenarioKeyError(f"mvpm.parameters: {len(names)} parameters; the unrolled active-set solve takes "
                                   f"at most {MAX_PARAMETERS}")
        n_sets = sum(math.comb(2 * len(names) + (2 ** m if m else 0), k) for k in range(len(names) + 1))
        if n_sets > MAX_ACTIVE_SETS:
            raise ScenarioKeyError(f"mvpm: {len(names)} parameters on a numerator of degree m = {m} give "
                                   f"{2 * len(names)} box and {2 ** m} zero-radius constraints, {n_sets} active sets "
                                   f"to enumerate in the loop; expected at most {MAX_ACTIVE_SETS} (fewer parameters "
                                   "or a lower-order model)")
        idx = [int(nm[len(prefix):]) for nm in names]
        beta = np.linalg.solve(basis_matrix(settings.basis, m), num)
        if any(abs(beta[i]) <= 1e-14 * np.max(np.abs(num)) for i in idx):
            bad = [names[j] for j, i in enumerate(idx) if abs(beta[i]) <= 1e-14 * np.max(np.abs(num))]
            raise ModelError(f"mvpm: coefficient(s) {', '.join(bad)} of the model are zero; a gain on them has no "
                             "effect")
        if settings.bounds is not None:
            if len(settings.bounds) != len(names):
                raise ScenarioTypeError(f"mvpm.bounds: {len(settings.bounds)} pairs for {len(names)} parameters "
                                        f"({', '.join(names)}); expected one [lo, hi] per parameter")
            lo, hi = tuple(float(b[0]) for b in settings.bounds), tuple(float(b[1]) for b in settings.bounds)
        elif default_bounds is not None:
            lo, hi = (float(default_bounds.lo),) * len(names), (float(default_bounds.hi),) * len(names)
        else:
            raise ScenarioKeyError("mvpm: no bounds; give [mvpm] bounds = [[lo, hi], ...] or [method] bounds")
        if 0 in idx:
            j = idx.index(0)
            if lo[j] <= 0:
                raise ScenarioTypeError(f"mvpm.bounds for {names[j]} = [{lo[j]}, {hi[j]}]: expected lo > 0 (the "
                                        "leading coefficient must keep its sign, or the relative degree changes)")
        out = cls(model=model, names=tuple(names), index=tuple(idx), lo=lo, hi=hi,
                  zero_radius=float(settings.zero_radius), basis=settings.basis)
        if zero_radius_of(out, np.clip(np.ones(len(names)), lo, hi)) >= 1.0:
            raise ModelError("mvpm: the model's zeros at theta = clip(1) lie on or outside the unit circle; the "
                             "time-varying inverse needs a minimum-phase model (a double integrator's ZOH has its "
                             "zero at z = -1); use vpm with an approximate inverse, e.g. vpm:zpetc+dob")
        return out

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def df(self) -> DirectForm:
        return DirectForm.from_tf(self.model)

    @property
    def d(self) -> int:
        return relative_degree(self.model)

    @property
    def m(self) -> int:
        return coefficients(self.model)[0].size - 1

    @property
    def Q(self) -> np.ndarray:
        return basis_matrix(self.basis, self.m)

    def structure(self) -> tuple:
        return (self.df.n, self.d, self.m, self.index, self.basis)

    def beta(self, b) -> list:
        """The basis coefficients of the (DirectForm-normalised) model numerator, for numpy or SX ``b``."""
        Qi = np.linalg.inv(self.Q)
        bz = [b[self.d + lag] for lag in range(self.m + 1)]
        return [sum((Qi[i, r] * bz[r] for r in range(self.m + 1) if Qi[i, r] != 0.0), 0.0 * bz[0])
                for i in range(self.m + 1)]

    def linear_in_theta(self, w, b) -> tuple[list, Any]:
        """sum_l w_l c_l(theta) as (coefficients on theta_j, constant), for weights w on c_0 .. c_m."""
        beta, Q = self.beta(b), self.Q
        row, const = [0.0] * self.n, 0.0
        for i in range(self.m + 1):
            a = sum((w[r] * Q[r, i] for r in range(self.m + 1) if Q[r, i] != 0.0), 0.0) * beta[i]
            if i in self.index:
                row[self.index.index(i)] = a
            else:
                const = const + a
        return row, const

    def coefficients_at(self, theta, b) -> list:
        """c_0 .. c_m (z-coefficients, DirectForm-normalised) at theta, for numpy or SX ``theta`` and ``b``."""
        beta, Q = self.beta(b), self.Q
        g = [theta[self.index.index(i)] * beta[i] if i in self.index else beta[i] for i in range(self.m + 1)]
        return [sum((Q[r, i] * g[i] for i in range(self.m + 1) if Q[r, i] != 0.0), 0.0 * g[0])
                for r in range(self.m + 1)]

    def regressors(self, v, b) -> tuple[list, Any]:
        """phi_j (one per parameter) and phi_0 (the fixed part) with y = phi_0 + sum_j theta_j phi_j,
        from the history v(k-1..k-n) of v = (1/A)[u]."""
        beta, Q, d = self.beta(b), self.Q, self.d
        parts = [beta[i] * sum((Q[r, i] * v[d + r - 1] for r in range(self.m + 1) if Q[r, i] != 0.0), 0.0)
                 for i in range(self.m + 1)]
        phi = [parts[i] for i in self.index]
        phi0 = sum((parts[i] for i in range(self.m + 1) if i not in self.index), 0.0 * parts[0])
        return phi, phi0


def zero_radius_of(mpm: MultiParameterModel, theta: np.ndarray) -> float:
    """The largest ``|zero|`` of Pv(z, theta) (numpy)."""
    c = np.array(mpm.coefficients_at(np.asarray(theta, float), mpm.df.b), float)
    return float(np.max(np.abs(np.roots(c)))) if c.size > 1 else 0.0



def true_parameters(scenario, mpm: MultiParameterModel, theta_true: np.ndarray) -> np.ndarray | None:
    """The theta that makes Pv equal the plant at each sample, shape (N, n), where it exists: the plant
    (and P' after a switch) has the model's denominator and numerator degree, and y = theta(k) P[u]
    scales every coefficient, so c_i = theta(k) b_plant_i.  None otherwise (then no
    ``rms_parameter_error`` is reported)."""
    num_m, den_m = coefficients(mpm.model)
    plants = [(0, scenario.plant_tf)]
    if scenario.plant.switch is not None:
        plants.append((scenario.switch_k, scenario.switch_tf))
    out = np.empty((theta_true.size, mpm.n))
    for start, P in plants:
        num, den = coefficients(P)
        if den.size != den_m.size or num.size != num_m.size or not np.allclose(den / den[0], den_m / den_m[0],
                                                                                rtol=0, atol=1e-9):
            return None
        Q = mpm.Q
        ratio = np.linalg.solve(Q, num / den[0]) / np.linalg.solve(Q, num_m / den_m[0])
        out[start:] = np.outer(theta_true[start:], ratio[list(mpm.index)])
    return out


def model_of(scenario) -> MultiParameterModel:
    """The :class:`MultiParameterModel` of a scenario's ``[mvpm]`` on the model its feedforward inverts, with its
    ``[method] bounds`` as the default bounds; built once per scenario (kept in ``scenario.memo``)."""
    memo = scenario.memo
    if "mvpm_model" not in memo:
        memo["mvpm_model"] = MultiParameterModel.from_settings(scenario.model_tf, scenario.mvpm,
                                                               scenario.method.bounds)
    return memo["mvpm_model"]

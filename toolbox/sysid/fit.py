"""A parametric model fitted to a measured frequency response (or, ``method="oe"``, to the time-domain data).

The model is the discrete transfer function

    G(z) = z^-D B(z) / A(z),   B = b_0 z^nb + ... + b_nb,   A = (z - 1)^ni (z^(na-ni) + a_1 z^(na-ni-1) + ...),

nb < na (strictly proper), D a known pure delay in samples, ni poles fixed at z = 1 (known integrators).  It is
fitted to the FRF values G_k at z_k = exp(j w_k Ts) by minimising the weighted complex output error

    V = sum_k ``|G_k - G(z_k)|^2`` / var_k,

the maximum-likelihood cost when the FRF errors are independent with variances var_k (Pintelon & Schoukens,
*System Identification: A Frequency Domain Approach*, 2nd ed., 2012), in three steps:

1. **Levy (1959)**: the linearised cost sum_k ``|B(z_k) - G_k A(z_k)|^2`` / var_k, one linear least-squares problem
   (the powers of z on the unit circle all have modulus 1: no frequency scaling is needed, unlike in s);
2. **Sanathanan & Koerner (1963)**: the same divided by ``|A_prev(z_k)|^2`` of the previous iterate, repeated until
   the coefficients settle (:data:`~toolbox.sysid.levy.SK_ITERATIONS` at most): it removes Levy's weighting by
   ``|A|^2``;
3. **Levenberg-Marquardt** (``scipy.optimize.least_squares(method="lm")``, analytic Jacobian) on V itself from
   the SK solution (SK's fixed point is not V's minimum).

**Integrators.**  A motion plant has poles at z = 1.  A free fit places them near 1 from the lowest lines alone,
where ``|G|`` is largest and the rows of the Levy problem are worst conditioned; with ``integrators = ni`` the poles
are fixed and the rest is fitted to G_k (z_k - 1)^ni (the weights carry the factor back, so V is unchanged).
The default is 0: give the integrators you know.  Poles found at z = 1 by a free fit are not counted as unstable
(:func:`toolbox.sysid.model.classify_poles`); the verdict is :attr:`~toolbox.sysid.model.FitResult.stable`, a field,
not a warning.

**Weights** are 1 / var_k: the variance of the periodic estimate, or from the coherence
(:meth:`FRFEstimate.noise_variance`); without either (one period), 1 / ``|G_k|^2`` (the relative error).

**Order** (``nb``, ``na`` not given): every na in 1 .. ``max_order`` with nb = na - 1 (the ZOH sample of an
na-th order plant has na - 1 zeros) is fitted, and the one of least MDL (Rissanen 1978, in the form P & S give
for the frequency domain) is kept: V + (n/2) ln(2F) with calibrated weights (n free parameters, F frequencies),
F ln(V / F) + (n/2) ln(2F) with relative ones.

**Continuous** (``continuous=True``): nb < na are the degrees in s of a continuous model sampled by ZOH with the
delay of D samples (:mod:`toolbox.sysid.continuous`).
"""

from __future__ import annotations

from ..core.progress import Progress
from ..core.schema import check_int, check_string
from ..errors import ScenarioTypeError
from .frf import FRFEstimate, estimate_frf
from .levy import Target, check_orders, discrete_fit, select
from .model import FitResult

__all__ = ["MAX_ORDER", "METHODS", "fit", "fit_frf"]

#: The largest na of the order selection.
MAX_ORDER = 8
#: ``fit(method=...)``.
METHODS = ("frf", "oe")


def fit_frf(frf: FRFEstimate, nb: int | None = None, na: int | None = None, *, delay: int = 0,
            integrators: int = 0, continuous: bool = False, max_order: int = MAX_ORDER) -> FitResult:
    """A transfer function fitted to ``frf`` (module docstring).

    Parameters
    ----------
    frf : FRFEstimate
    nb, na : int, optional
        Degrees of B and A in z (in s with ``continuous``), nb < na; neither: selected by MDL over na = 1 ..
        ``max_order``, nb = na - 1.
    delay : int
        D, samples of pure delay (folded into ``den``).
    integrators : int
        Poles fixed at z = 1 (s = 0), counted in na.
    continuous : bool
        Fit a continuous model sampled by ZOH (:func:`toolbox.sysid.continuous.fit_continuous`).
    max_order : int

    Raises
    ------
    ScenarioTypeError
        Bad degrees, delay, integrator count; more parameters than the FRF has values.
    """
    nb, na, ni, D = check_orders(nb, na, integrators, delay)
    top = check_int(max_order, "max_order", minimum=max(1, ni))
    if continuous:
        from .continuous import fit_continuous

        return fit_continuous(frf, nb, na, delay=D, integrators=ni, max_order=top)
    t = Target.of(frf, D, ni)
    F = len(t.z)
    if nb is not None:
        if nb + 1 + na - ni > 2 * F:
            raise ScenarioTypeError(f"order nb = {nb}, na = {na}: {nb + 1 + na - ni} parameters from {F} "
                                    "frequencies; expected at most twice as many values as parameters")
        return discrete_fit(frf, t, nb, na, D, ni)
    orders = [m for m in range(max(1, ni), top + 1) if m + m - ni <= 2 * F]
    fits = {}
    with Progress(len(orders), "identify (MDL over orders)", unit="fit") as bar:
        for m in orders:
            fits[(m - 1, m)] = discrete_fit(frf, t, m - 1, m, D, ni)
            bar.update(1, order=f"{m - 1},{m}")
    if not fits:
        raise ScenarioTypeError(f"the FRF has {F} frequencies: too few for any order up to {top}")
    return select(fits)


def fit(data, nb: int | None = None, na: int | None = None, *, method: str = "frf", delay: int = 0,
        integrators: int = 0, continuous: bool = False, period: int | None = None,
        max_order: int = MAX_ORDER) -> FitResult:
    """Fit a model to ``data``: an :class:`FRFEstimate`, or a log (its FRF estimated first, ``period`` passed
    on); ``method="oe"`` fits the output error of a log in the time domain (:func:`toolbox.sysid.oe.fit_oe`).

    Raises
    ------
    ScenarioKeyError
        An unknown method.
    ScenarioTypeError
        An option that does not fit the method (an FRF to ``oe``, ``continuous`` with ``oe``).
    """
    check_string(method, "method", METHODS)
    if method == "oe":
        if isinstance(data, FRFEstimate):
            raise ScenarioTypeError("method = 'oe' fits a log's time series; got an FRFEstimate")
        if continuous:
            raise ScenarioTypeError("continuous = True is a method = 'frf' option")
        from .oe import fit_oe

        return fit_oe(data, nb, na, delay=delay, integrators=integrators, max_order=max_order)
    frf = data if isinstance(data, FRFEstimate) else estimate_frf(data, period=period)
    return fit_frf(frf, nb, na, delay=delay, integrators=integrators, continuous=continuous, max_order=max_order)

"""``python -m toolbox identify LOG.csv --out DIR``: a plant model from an experiment's log, and its files.

    DIR/model.toml     top-level Ts and [model] num, den (descending powers of z, the delay folded in; bit for bit)
    DIR/frf.csv        f_hz, re, im and the variance (periodic) or the coherence (Welch), one row per line or bin
    DIR/report.md      the log, the FRF estimate, the model, its poles, stability, the order criterion, residuals
    DIR/fit.png        the FRF with the model, the coherence or noise level, the residuals
    DIR/manifest.json  versions, command, the log's SHA-256, the settings

The FRF is estimated whatever the method (:func:`toolbox.sysid.estimate_frf`); ``method="frf"`` fits it
(:func:`toolbox.sysid.fit_frf`), ``method="oe"`` fits the time series (:func:`toolbox.sysid.fit_oe`) and the
FRF is shown beside the model.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core import jsonio
from ..core.schema import check_string
from ..errors import ScenarioTypeError
from ..run.output import manifest
from .fit import METHODS, fit
from .frf import FRFEstimate, estimate_frf
from .log import COLUMNS, Log, read_log
from .model import FitResult, write_model

__all__ = ["Identified", "identify", "parse_count", "parse_floats", "parse_order"]


@dataclass(frozen=True, eq=False)
class Identified:
    """What :func:`identify` found and wrote."""

    frf: FRFEstimate
    fit: FitResult
    paths: dict[str, Path] = field(repr=False)
    warnings: tuple[str, ...] = ()


def parse_order(text: str | None) -> tuple[int, int] | None:
    """``"NB,NA"`` -> (nb, na); None -> None (ScenarioTypeError naming the text otherwise)."""
    if text is None:
        return None
    parts = [p.strip() for p in str(text).split(",")]
    try:
        nb, na = (int(p) for p in parts) if len(parts) == 2 else (None, None)
    except ValueError:
        nb = na = None
    if nb is None:
        raise ScenarioTypeError(f"--order = {text!r}: expected NB,NA (two integers, the degrees in z, NB < NA)")
    return nb, na


def parse_floats(text: str | None, name: str, count: int) -> list[float] | None:
    """An option's ``count`` comma-separated finite numbers (``--band F1,F2``), None when not given."""
    if text is None:
        return None
    try:
        vals = [float(p) for p in str(text).split(",")]
    except ValueError:
        vals = []
    if len(vals) != count or not all(np.isfinite(vals)):
        raise ScenarioTypeError(f"{name} = {text!r}: expected {count} finite number(s)" +
                                (" separated by a comma" if count > 1 else ""))
    return vals


def parse_count(text: str | None, name: str) -> int | None:
    """An option's integer (``--delay``, ``--period``, ...), None when not given."""
    if text is None:
        return None
    try:
        return int(str(text).strip())
    except ValueError:
        raise ScenarioTypeError(f"{name} = {text!r}: expected an integer") from None


def _log_hash(source: Any, lg: Log) -> dict[str, Any]:
    if isinstance(source, (str, Path)):
        path = Path(source)
        out = {"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
        side = path.with_suffix(".json")
        if side.is_file():
            out["json_sha256"] = hashlib.sha256(side.read_bytes()).hexdigest()
        return out
    h = hashlib.sha256()
    for c in COLUMNS:
        if lg.column(c) is not None:
            h.update(c.encode() + np.ascontiguousarray(lg.column(c), "<f8").tobytes())
    return {"path": None, "sha256": h.hexdigest()}


def _write_frf(path: Path, frf: FRFEstimate) -> Path:
    name = "coherence" if frf.coherence is not None else "variance"
    extra = frf.coherence if frf.coherence is not None else frf.variance
    extra = np.full(len(frf.f_hz), np.nan) if extra is None else extra
    G = frf.response
    np.savetxt(path, np.column_stack([frf.f_hz, G.real, G.imag, extra]), delimiter=",",
               header=f"f_hz,re,im,{name}", comments="", fmt="%.17g")
    return path


def _poles_table(ft: FitResult) -> list[str]:
    poles = np.roots(ft.den) if len(ft.den) > 1 else np.zeros(0)
    rows = ["| pole z | abs | f [Hz] | damping |", "|---|---|---|---|"]
    for p in sorted(poles, key=lambda p: (abs(np.angle(p)), -abs(p))):
        if p.imag < -1e-12:
            continue
        if abs(p) == 0:
            rows.append("| 0 (delay) | 0 | | |")
            continue
        s = np.log(complex(p)) / ft.Ts
        zeta = -s.real / abs(s) if abs(s) > 0 else float("nan")
        rows.append(f"| {p.real:.9g}{p.imag:+.9g}j | {abs(p):.9g} | {abs(s) / (2 * np.pi):.4g} | {zeta:.4g} |")
    return rows


def report_markdown(frf: FRFEstimate, ft: FitResult, log_info: dict[str, Any], settings: dict[str, Any],
                    caught: tuple[str, ...]) -> str:
    """``report.md``: the log, the FRF, the model, its poles, stability, criterion and residuals."""
    G = frf.response
    rel = np.abs(G - ft.response(frf.f_hz)) / np.abs(G)
    var = frf.noise_variance()
    lines = [f"# Identification of {log_info.get('path') or 'a log'}", "",
             f"- log: {log_info['N']} samples, Ts = {log_info['Ts']!r} s, SHA-256 {log_info['sha256'][:16]}",
             f"- settings: {json.dumps(settings)}",
             f"- FRF: {frf.method}; {len(frf.f_hz)} frequencies, {frf.f_hz.min():.4g} .. {frf.f_hz.max():.4g} Hz",
             f"- fit: {ft.method}", f"- model: nb = {ft.nb}, na = {ft.na}, delay = {ft.delay} samples, integrators "
             f"fixed = {ft.integrators}",
             f"- stable: {'yes' if ft.stable else 'NO'}" + ("" if ft.stable else f" (poles outside the unit circle: "
                                                               f"{', '.join(f'{p:.6g}' for p in ft.unstable_poles)})"),
             f"- criterion: {ft.criterion['name']} = {ft.criterion['value']:.6g}, weighted cost V = "
             f"{ft.criterion['cost']:.6g}, {ft.criterion['parameters']} parameters",
             f"- relative residual |G - model| / |G| at the FRF's frequencies: median {np.median(rel):.3g}, 90th "
             f"percentile {np.percentile(rel, 90):.3g}, max {rel.max():.3g}"]
    if var is not None:
        lines.append(f"- the FRF's own relative standard deviation: median {np.median(np.sqrt(var) / np.abs(G)):.3g}")
    for w in caught:
        lines.append(f"- warning: {w}")
    lines += ["", "## Model", "", f"num = {[float(v) for v in ft.num]}", "", f"den = {[float(v) for v in ft.den]}",
              "", "## Poles", "", *_poles_table(ft)]
    if "table" in ft.criterion:
        lines += ["", "## Order selection", "", "| nb,na | criterion |", "|---|---|"]
        lines += [f"| {k} | {v:.6g} |" for k, v in ft.criterion["table"].items()]
    return "\n".join(lines) + "\n"


def identify(log: Any, out: str | Path, *, order: tuple[int, int] | None = None, delay: int = 0,
             method: str = "frf", period: int | None = None, integrators: int = 0, continuous: bool = False,
             transient_periods: int = 1, plot: bool = True) -> Identified:
    """Estimate the FRF of ``log``, fit a model, and write the files of the module docstring into ``out``.

    Parameters
    ----------
    log : path, Log, DataFrame or dict
    out : path
    order : (nb, na), optional
        Degrees in z (in s with ``continuous``); default: selected (:mod:`toolbox.sysid.fit`).
    delay, method, period, integrators, continuous, transient_periods
        As :func:`toolbox.sysid.fit` and :func:`toolbox.sysid.estimate_frf`.
    plot : bool
        Write ``fit.png``.

    Returns
    -------
    Identified
        The FRF, the fit, the paths written and the warnings raised (their messages; also in the report).
    """
    check_string(method, "method", METHODS)
    lg = read_log(log)
    nb, na = order if order is not None else (None, None)
    settings = {"method": method, "order": list(order) if order else None, "delay": delay, "period": period,
                "integrators": integrators, "continuous": continuous, "transient_periods": transient_periods}
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        frf = estimate_frf(lg, period=period, transient_periods=transient_periods)
        data = frf if method == "frf" else lg
        ft = fit(data, nb, na, method=method, delay=delay, integrators=integrators, continuous=continuous)
    caught = tuple(dict.fromkeys(str(w.message) for w in rec if issubclass(w.category, UserWarning)))
    for w in rec:   # recorded for the report, and passed on to the caller
        warnings.warn(w.message, w.category, stacklevel=2)
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    info = {**_log_hash(log, lg), "N": lg.N, "Ts": lg.Ts}
    paths = {"model": write_model(d / "model.toml", ft), "frf": _write_frf(d / "frf.csv", frf)}
    paths["report"] = d / "report.md"
    paths["report"].write_text(report_markdown(frf, ft, info, settings, caught))
    if plot:
        from .plot import plot_fit

        paths["figure"] = d / "fit.png"
        plot_fit(frf, ft, paths["figure"])
    paths["manifest"] = d / "manifest.json"
    extra = {"log": info, "settings": settings, "frf": frf.method, "fit": ft.method, "order": [ft.nb, ft.na],
             "stable": ft.stable, "criterion": {k: v for k, v in ft.criterion.items() if k != "table"},
             "warnings": list(caught), "outputs": [p.name for p in paths.values()]}
    paths["manifest"].write_text(jsonio.dumps(manifest([], extra), indent=2, default=str) + "\n")
    return Identified(frf=frf, fit=ft, paths=paths, warnings=caught)

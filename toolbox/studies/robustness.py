"""How robust is the verdict?  Monte Carlo over the plant's difference from the model, on each Fig. 5 case.

The paper compares vpm+dob with fixed+dob on one plant, the model itself.  Here the ``[model]`` stays the paper's
nominal P (written out, so that it does not follow the plant), and what is drawn, independently per draw, is
everything the model does not know:

================  ======================================  ==============================================
column            drawn                                   how it enters
================  ======================================  ==============================================
plant_gain        uniform [0.8, 1.2]                      the plant's velocity gain lim (z-1) P(z) at
                                                          z = 1, as a factor on the nominal's
plant_zero        -1 + d uniform [0.9, 1.1] x d0          the zero, d0 its nominal distance from -1
plant_pole        uniform [0.990, 0.994]                  the slow pole (the other stays at z = 1)
theta_amplitude   uniform [0, 0.3]                        the sine theta rule's amplitude (41)
theta_omega       log-uniform [0.2, 5] rad/s              its frequency
noise_sigma       one of 0, 1e-5, 1e-4                    measurement noise on y (seed: the draw's index)
q_d_cutoff_hz     log-uniform [20, 110] Hz                Q_d as a 2nd-order Butterworth
================  ======================================  ==============================================

**Choices made here** (module constants; the docs page states them): the plant is K (z - z0) / ((z - 1)(z - p)),
as every Fig. 5 case's is (another plant is refused by name); K is set so that the velocity gain K (1 - z0) /
(1 - p) is ``plant_gain`` times the nominal's, so that moving the zero or the pole does not change the gain as
well (a 0.990 pole alone would lower it 20 %).  Fig. 5(a)'s theta is a line (40): it has no amplitude or
frequency, so it keeps its rule and those columns are empty.  Fig. 5(e)'s switched plant P' stays as written.

Each draw is a point of :func:`toolbox.run.batch.batch_metrics` (each draw is its own model, so its scenario is
built and validated: that check is the draw's nominal stability).  A draw the scenario refuses as unstable is
counted as ``unstable``, one that diverges or fails otherwise as ``failed``, with its message: none is dropped.
The probability that vpm+dob beats fixed+dob (rms_e ratio < 1, the verdict's rule) is over the ``ok`` draws,
with a Wilson 95 % interval; the unstable and failed are counted beside it.

Draw ``i`` of a case is the ``i``-th value of one random stream per column (``numpy.random.SeedSequence(seed,
spawn_key=(case, column))``), so the first k draws of any run are the same numbers whatever ``draws`` is.
Rows are appended to ``draws.csv`` as tasks finish (a stopped run keeps what it finished).

    python -m toolbox study robustness [--out DIR] [--draws N] [--seed S] [--workers W] [--dask ADDR]
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
import zlib
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import config as toolbox_config
from ..assembly.validate import load_scenario
from ..core import jsonio
from ..core.axes import scenario_values
from ..core.procs import die_with_parent
from ..core.progress import Progress
from ..core.registry import estimator_kind, load_plugins, loaded_plugins
from ..core.trust import apply as apply_trust
from ..core.trust import settings as trust_settings
from ..errors import ScenarioError, UnstableModelError
from ..run.batch import batch_metrics
from ..run.output import manifest, markdown_table
from ..scenario import Scenario
from .paper_verdict import LOST_TRACKING_RMS_E

__all__ = ["SUMMARY", "CASES", "COLUMNS", "DRAWN", "Config", "draws", "draw_values", "main", "nominal_ratios", "page",
           "read_draws", "run", "summarize", "summarize_dir", "wilson"]

#: The study's line in ``python -m toolbox list``.
SUMMARY = "Monte Carlo over the plant's difference from the model: P(vpm+dob beats fixed+dob) per Fig. 5 case"
#: The cases of Fig. 5, each drawn from.
CASES = ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e")
#: The two methods compared on every draw.
METHODS = ("vpm+dob", "fixed+dob")
#: Draws per task: enough to amortise a task's start, few enough that a stopped run loses little.
DRAWS_PER_TASK = 64
#: The standard normal's 97.5 % quantile: the Wilson intervals are 95 %.
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Drawn:
    """One drawn column: ``kind`` uniform | loguniform | choice, its range (or choices) and what it sets."""

    name: str
    kind: str
    low: float = 0.0
    high: float = 0.0
    choices: tuple[float, ...] = ()
    doc: str = ""


#: What each draw varies, with its distribution (:class:`Drawn`).
DRAWN = (
    Drawn("plant_gain", "uniform", 0.8, 1.2, doc="velocity gain factor"),
    Drawn("plant_zero", "uniform", 0.9, 1.1, doc="distance of the zero from -1, factor on the nominal's"),
    Drawn("plant_pole", "uniform", 0.990, 0.994, doc="slow pole"),
    Drawn("theta_amplitude", "uniform", 0.0, 0.3, doc="sine theta amplitude (not fig5a)"),
    Drawn("theta_omega", "loguniform", 0.2, 5.0, doc="sine theta frequency [rad/s] (not fig5a)"),
    Drawn("noise_sigma", "choice", choices=(0.0, 1e-5, 1e-4), doc="measurement noise sigma"),
    Drawn("q_d_cutoff_hz", "loguniform", 20.0, 110.0, doc="Q_d cutoff [Hz]"),
)
#: The columns of the study's table, one row per case and draw.
COLUMNS = ("case", "draw", *(d.name for d in DRAWN), "status", "error", "rms_e_vpm_dob", "rms_e_fixed_dob",
           "ratio")


@dataclass(frozen=True)
class Config:
    """The study's settings.  ``estimator``: the VPM's (the paper's seek by default; ``closed_form`` is the
    cheap one); ``workers``: local processes (None: all cores; 1: this process); ``dask``: a dask.distributed
    scheduler address instead."""

    cases: tuple[str, ...] = CASES
    draws: int = 100_000
    seed: int = 0
    estimator: str = "seek"
    workers: int | None = None
    dask: str | None = None
    methods: tuple[str, ...] = field(default=METHODS)

    def __post_init__(self) -> None:
        if isinstance(self.draws, bool) or not isinstance(self.draws, int) or self.draws < 1:
            raise ScenarioError(f"robustness: draws = {self.draws!r}; expected an integer >= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ScenarioError(f"robustness: seed = {self.seed!r}; expected an integer >= 0")
        bad = [c for c in self.cases if c not in CASES]
        if bad:
            raise ScenarioError(f"robustness: case {bad[0]!r}; expected some of {', '.join(CASES)}")
        estimator_kind(self.estimator, "robustness.estimator")   # refused by name here, not in every draw's row
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(self.workers, int)
                                         or self.workers < 1):
            raise ScenarioError(f"robustness: workers = {self.workers!r}; expected an integer >= 1")


def _stream(seed: int, case: str, column: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(zlib.crc32(case.encode()), column)))


def draws(case: str, n: int, seed: int = 0, start: int = 0) -> dict[str, np.ndarray]:
    """Draws ``start`` to ``start + n - 1`` of ``case``: column -> (n,) values (module docstring: one stream per
    column, so draw i does not depend on n)."""
    out: dict[str, np.ndarray] = {}
    for j, d in enumerate(DRAWN):
        rng = _stream(seed, case, j)
        if d.kind == "choice":
            vals = np.asarray(d.choices)[rng.integers(0, len(d.choices), start + n)]
        elif d.kind == "uniform":
            vals = rng.uniform(d.low, d.high, start + n)
        else:
            vals = np.exp(rng.uniform(math.log(d.low), math.log(d.high), start + n))
        out[d.name] = vals[start:]
    return out


@dataclass(frozen=True)
class Nominal:
    """The nominal plant K0 (z - z0) / ((z - 1)(z - p0)) of a case, and whether its theta is a sine."""

    K0: float
    z0: float
    p0: float
    sine: bool
    num: tuple[float, ...]
    den: tuple[float, ...]


def nominal(sc: Scenario) -> Nominal:
    """The case's plant read as K0 (z - z0) / ((z - 1)(z - p0)); refused by name if it is not of that form."""
    num = [float(v) for v in np.trim_zeros(np.asarray(sc.plant_tf.num[0][0], float), "f")]
    den = [float(v) for v in np.asarray(sc.plant_tf.den[0][0], float)]
    poles = np.sort(np.roots(den).real) if len(den) == 3 else np.array([])
    if len(num) != 2 or len(den) != 3 or den[0] != 1.0 or not np.isclose(poles[-1], 1.0, atol=1e-9):
        raise ScenarioError(f"robustness: {sc.name}'s plant num = {num}, den = {den}; expected K (z - z0) / ((z - 1)"
                            "(z - p)), the Fig. 5 cases' form")
    return Nominal(num[0], -num[1] / num[0], float(poles[0]), sc.plant.theta.kind == "sine", tuple(num), tuple(den))


def draw_values(nom: Nominal, row: Mapping[str, float], index: int) -> dict[str, Any]:
    """The scenario values of one draw (module docstring's table)."""
    z = -1.0 + (1.0 + nom.z0) * row["plant_zero"]
    p = row["plant_pole"]
    K = row["plant_gain"] * nom.K0 * (1.0 - nom.z0) / (1.0 - nom.p0) * (1.0 - p) / (1.0 - z)
    values: dict[str, Any] = {"plant.num": [K, -K * z], "plant.den": [1.0, -(1.0 + p), p],
                              "model": {"num": list(nom.num), "den": list(nom.den)},
                              "noise": {"sigma": float(row["noise_sigma"]), "seed": int(index)},
                              "q_d_cutoff_hz": float(row["q_d_cutoff_hz"])}
    if nom.sine:
        values["plant.theta.amplitude"] = float(row["theta_amplitude"])
        values["plant.theta.omega"] = float(row["theta_omega"])
    return values


def _init_worker(plugins: Sequence[str], trust: Mapping[str, Sequence[str]]) -> None:
    die_with_parent()
    load_plugins(plugins)
    apply_trust(trust)


def run_task(case: str, items: Sequence[tuple[int, dict[str, float]]], methods: Sequence[str], estimator: str,
             plugins: Sequence[str] = (), trust: Mapping[str, Sequence[str]] | None = None) -> list[dict[str, Any]]:
    """Draws ``items`` (index, columns) of ``case``: one row each (:data:`COLUMNS`).  Module-level, so that
    worker processes and Dask workers run it."""
    load_plugins(plugins)
    apply_trust(trust)
    sc = load_scenario(case)
    nom = nominal(sc)
    values = [scenario_values(draw_values(nom, row, i)) for i, row in items]
    got = batch_metrics(sc, values, methods, estimator, check_dob=False)   # (module docstring)
    rows = []
    for (i, row), res in zip(items, got):
        out = {"case": case, "draw": i, **{k: float(v) for k, v in row.items()}, "status": "ok", "error": "",
               "rms_e_vpm_dob": math.nan, "rms_e_fixed_dob": math.nan, "ratio": math.nan}
        if not nom.sine:
            out["theta_amplitude"] = out["theta_omega"] = math.nan
        bad = [r for r in res if isinstance(r, Exception)]
        if bad:
            out["status"] = "unstable" if any(isinstance(b, UnstableModelError) for b in bad) else "failed"
            out["error"] = " ".join(f"{type(bad[0]).__name__}: {bad[0]}".split())[:300]
        else:
            v, f = (float(r["rms_e"]) for r in res)
            out.update(rms_e_vpm_dob=v, rms_e_fixed_dob=f, ratio=v / f if f > 0 else math.nan)
        rows.append(out)
    return rows


def nominal_ratios(config: Config) -> dict[str, float]:
    """Per case, rms_e(vpm+dob) / rms_e(fixed+dob) at the paper's own plant, theta, Q_d and no noise: where the
    draws start from (the same path as a draw: :func:`toolbox.run.batch.batch_metrics`)."""
    out = {}
    for case in config.cases:
        got = batch_metrics(load_scenario(case), [{}], list(config.methods), config.estimator, check_dob=False)[0]
        if any(isinstance(g, Exception) for g in got):
            out[case] = math.nan
        else:
            v, f = (float(g["rms_e"]) for g in got)
            out[case] = v / f if f > 0 else math.nan
    return out


def _tasks(config: Config) -> Iterator[tuple[str, list[tuple[int, dict[str, float]]]]]:
    for case in config.cases:
        table = draws(case, config.draws, config.seed)
        for start in range(0, config.draws, DRAWS_PER_TASK):
            stop = min(config.draws, start + DRAWS_PER_TASK)
            yield case, [(i, {k: float(v[i]) for k, v in table.items()}) for i in range(start, stop)]


def run(config: Config = Config(), out: str | Path | None = None, progress: bool = True) -> dict[str, Any]:
    """Every draw of every case; rows appended to ``out/draws.csv`` as tasks finish (when ``out`` is given).
    Returns ``{"rows", "summary", "seconds", "config"}``."""
    settings = {"plugins": loaded_plugins(), "trust": trust_settings()}
    rows: list[dict[str, Any]] = []
    fh = writer = None
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        fh = open(Path(out) / "draws.csv", "w", newline="", encoding="utf-8")
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
    t0 = time.perf_counter()
    # the draws' own count (outer: the study's count of runs does not see the workers' runs)
    bar = Progress(len(config.cases) * config.draws, "robustness", unit="draw", outer=True) if progress else None

    def emit(got: list[dict[str, Any]]) -> None:
        rows.extend(got)
        if writer is not None:
            writer.writerows(got)
            fh.flush()
        if bar is not None:
            bar.update(len(got))

    args = (list(config.methods), config.estimator)
    try:
        if config.dask:
            _run_dask(config.dask, _tasks(config), args, settings, emit)
        elif (config.workers or os.cpu_count() or 1) <= 1:
            for case, items in _tasks(config):
                emit(run_task(case, items, *args, **settings))
        else:
            _run_pool(config.workers or os.cpu_count() or 2, _tasks(config), args, settings, emit)
    finally:
        if fh is not None:
            fh.close()
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    summary = summarize(rows, config)
    for case, ratio in nominal_ratios(config).items():
        summary[case]["nominal_ratio"] = ratio
    return {"rows": rows, "summary": summary, "seconds": seconds, "config": config}


def _run_pool(n: int, tasks: Iterator, args: tuple, settings: Mapping[str, Any], emit) -> None:
    if toolbox_config.compiled_default():   # compile each structure once, here, before the workers fork
        first = next(tasks, None)
        if first is None:
            return
        emit(run_task(*first, *args, **settings))
    with ProcessPoolExecutor(n, initializer=_init_worker, initargs=(settings["plugins"], settings["trust"])) as pool:
        pending = set()
        for task in tasks:
            pending.add(pool.submit(run_task, *task, *args, **settings))
            if len(pending) >= 4 * n:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    emit(f.result())
        for f in pending:
            emit(f.result())


def _run_dask(address: str, tasks: Iterator, args: tuple, settings: Mapping[str, Any], emit) -> None:
    from dask.distributed import Client, as_completed

    with Client(address) as client:
        limit = max(8, 2 * sum(client.nthreads().values()))
        first = [client.submit(run_task, *t, *args, **settings, pure=False) for t in _take(tasks, limit)]
        queue = as_completed(first)
        for fut in queue:
            emit(fut.result())
            for t in _take(tasks, 1):
                queue.add(client.submit(run_task, *t, *args, **settings, pure=False))


def _take(it: Iterator, n: int) -> list:
    out = []
    for _ in range(n):
        x = next(it, None)
        if x is None:
            break
        out.append(x)
    return out


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of k successes in n trials (NaN, NaN for n = 0)."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


#: Bins per column for the conditional win probabilities (quantiles of the ok draws).
BINS = 5


def summarize(rows: Sequence[Mapping[str, Any]], config: Config) -> dict[str, Any]:
    """Per case: counts, P(vpm+dob beats fixed+dob) with its Wilson interval, the ratio's quantiles, and the win
    probability conditional on each drawn column's quintile (which draws flip the verdict)."""
    out: dict[str, Any] = {}
    for case in config.cases:
        mine = [r for r in rows if r["case"] == case]
        ok = [r for r in mine if r["status"] == "ok" and math.isfinite(float(r["ratio"]))]
        ratio = np.array([float(r["ratio"]) for r in ok])
        wins = int(np.sum(ratio < 1.0))
        lo, hi = wilson(wins, len(ok))
        lost = sum(max(float(r["rms_e_vpm_dob"]), float(r["rms_e_fixed_dob"])) > LOST_TRACKING_RMS_E for r in ok)
        entry = {"draws": len(mine), "ok": len(ok), "unstable": sum(r["status"] == "unstable" for r in mine),
                 "failed": sum(r["status"] == "failed" for r in mine), "lost_tracking": int(lost), "vpm_wins": wins,
                 "p_vpm_wins": wins / len(ok) if ok else math.nan, "wilson95": [lo, hi],
                 "ratio_quantiles": {f"q{int(q * 100):02d}": float(np.quantile(ratio, q)) if ok else math.nan
                                     for q in (0.05, 0.25, 0.5, 0.75, 0.95)},
                 "conditional": {}}
        for d in DRAWN:
            x = np.array([float(r[d.name]) for r in ok])
            if not ok or not np.all(np.isfinite(x)):
                continue
            edges = (np.unique(x) if d.kind == "choice" else np.quantile(x, np.linspace(0, 1, BINS + 1)))
            bins = []
            if d.kind == "choice":
                for v in edges:
                    sel = ratio[x == v]
                    k = int(np.sum(sel < 1))
                    bins.append({"low": float(v), "high": float(v), "n": int(sel.size), "p": k / sel.size,
                                 "wilson95": list(wilson(k, int(sel.size)))})
            else:
                idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, BINS - 1)
                for b in range(BINS):
                    sel = ratio[idx == b]
                    k = int(np.sum(sel < 1))
                    bins.append({"low": float(edges[b]), "high": float(edges[b + 1]), "n": int(sel.size),
                                 "p": k / sel.size if sel.size else math.nan,
                                 "wilson95": list(wilson(k, int(sel.size)))})
            ps = [b["p"] for b in bins if b["n"]]
            entry["conditional"][d.name] = {"bins": bins, "spread": max(ps) - min(ps) if ps else math.nan}
        out[case] = entry
    return out


def _fmt(x: float, digits: int = 3) -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def tables(summary: Mapping[str, Any]) -> tuple[str, str]:
    """The probability table and the conditional table (Markdown)."""
    rows = []
    for case, s in summary.items():
        q = s["ratio_quantiles"]
        rows.append({"case": case, "draws": s["draws"], "ok": s["ok"], "unstable": s["unstable"],
                     "failed": s["failed"], "ratio at the nominal plant": _fmt(s.get("nominal_ratio", math.nan)),
                     "P(vpm+dob beats fixed+dob)": _fmt(s["p_vpm_wins"], 4),
                     "Wilson 95 %": f"[{_fmt(s['wilson95'][0], 4)}, {_fmt(s['wilson95'][1], 4)}]",
                     "ratio q05": _fmt(q["q05"]), "q25": _fmt(q["q25"]), "median": _fmt(q["q50"]),
                     "q75": _fmt(q["q75"]), "q95": _fmt(q["q95"]), "lost tracking": s["lost_tracking"]})
    cond = []
    for case, s in summary.items():
        ranked = sorted(s["conditional"].items(), key=lambda kv: -(kv[1]["spread"] if kv[1]["spread"] == kv[1]["spread"]
                                                                     else -1))
        for name, c in ranked[:3]:
            full = [b for b in c["bins"] if b["n"]]
            lo, hi = min(full, key=lambda b: b["p"]), max(full, key=lambda b: b["p"])
            cond.append({"case": case, "column": name, "spread of P over its bins": _fmt(c["spread"]),
                         "P by bin, lowest to highest value": ", ".join(_fmt(b["p"], 2) for b in c["bins"]),
                         "least P": f"{_fmt(lo['p'])} at {_fmt(lo['low'], 4)}..{_fmt(lo['high'], 4)}",
                         "most P": f"{_fmt(hi['p'])} at {_fmt(hi['low'], 4)}..{_fmt(hi['high'], 4)}"})
    return markdown_table(rows), markdown_table(cond)


def page(summary: Mapping[str, Any], config: Config, seconds: float) -> str:
    """The docs page's generated part (docs/robustness.md between its markers)."""
    prob, cond = tables(summary)
    cfg = {k: v for k, v in asdict(config).items() if k not in ("workers", "dask")}
    return (f"Configuration: `{json.dumps(cfg)}` ({seconds:.0f} s on this machine).  Rerun: `python -m toolbox "
            f"study robustness --draws {config.draws} --seed {config.seed}`.\n\n{prob}\n\n"
            "Which draws move the verdict: the three columns whose quintile bins differ most in P(vpm+dob wins), "
            f"per case (all columns and bins: summary.json).\n\n{cond}\n")


def plot(rows: Sequence[Mapping[str, Any]], summary: Mapping[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(summary)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6.5))
    for case in cases:
        r = np.array([float(x["ratio"]) for x in rows if x["case"] == case and x["status"] == "ok"])
        r = r[np.isfinite(r) & (r > 0)]
        if r.size:
            axes[0].hist(np.log10(r), bins=80, histtype="step", label=case)
    axes[0].axvline(0.0, color="k", lw=0.8)
    axes[0].set_xlabel("log10 rms_e(vpm+dob) / rms_e(fixed+dob)   (< 0: vpm+dob wins)")
    axes[0].legend(fontsize="small")
    names = [d.name for d in DRAWN]
    for case in cases:
        sp = [summary[case]["conditional"].get(n, {}).get("spread", math.nan) for n in names]
        axes[1].plot(range(len(names)), sp, "o-", label=case)
    axes[1].set_xticks(range(len(names)), names, rotation=20, fontsize="small")
    axes[1].set_ylabel("spread of P(win) over quintiles")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(results: Mapping[str, Any], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    config = results["config"]
    (out / "summary.json").write_text(jsonio.dumps(
        {"config": asdict(config), "seconds": results["seconds"], "summary": results["summary"],
         "manifest": manifest([load_scenario(c) for c in config.cases], {"study": "robustness"})},
        indent=2, default=list) + "\n")
    text = page(results["summary"], config, results["seconds"])
    (out / "table.md").write_text(text)
    plot(results["rows"], results["summary"], out / "robustness.png")


def read_draws(out: str | Path) -> list[dict[str, Any]]:
    """The rows of ``out/draws.csv`` (numbers as floats, draw as int): a finished run's, or a stopped run's (its
    finished tasks)."""
    rows = []
    with open(Path(out) / "draws.csv", newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = dict(r)
            row["draw"] = int(r["draw"])
            for k in COLUMNS:
                if k not in ("case", "draw", "status", "error"):
                    row[k] = float(r[k])
            rows.append(row)
    return rows


def summarize_dir(out: str | Path, config: Config, seconds: float) -> dict[str, Any]:
    """Summarise ``out/draws.csv`` again and write the study's files from it (:func:`write`): for a run that was
    stopped, or one written by an earlier version of the summary.  ``config`` and ``seconds`` are the run's."""
    rows = read_draws(out)
    summary = summarize(rows, config)
    for case, ratio in nominal_ratios(config).items():
        summary[case]["nominal_ratio"] = ratio
    results = {"rows": rows, "summary": summary, "seconds": seconds, "config": config}
    write(results, Path(out))
    return results


#: The study's options the CLI passes (``python -m toolbox study robustness --draws N ...``).
OPTIONS = ("draws", "seed", "workers", "dask", "estimator", "cases")


def main(out: str | Path = "results/robustness", config: Config = Config(), **options: Any) -> dict[str, Any]:
    bad = [k for k in options if k not in OPTIONS]
    if bad:
        raise ScenarioError(f"study robustness: option {bad[0]!r}; expected some of {', '.join(OPTIONS)}")
    if isinstance(options.get("cases"), str):
        options["cases"] = tuple(c.strip() for c in options["cases"].split(",") if c.strip())
    config = replace(config, **options)
    out = Path(out)
    results = run(config, out)
    write(results, out)
    print((out / "table.md").read_text())
    print(f"wrote {out}/draws.csv, summary.json, table.md, robustness.png")
    return results

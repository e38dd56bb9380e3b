"""Command line: ``python -m toolbox`` or ``vpmff``.

    python -m toolbox run SCENARIO [--out DIR] [--methods none,fixed] [--estimator seek]
    python -m toolbox list
    python -m toolbox show SCENARIO
    python -m toolbox study NAME [--out DIR]
    python -m toolbox sweep SWEEP --out DIR [--workers N] [--dask ADDRESS] [--resume]
    python -m toolbox plot-sweep DIR [--metric rms_e] [--x AXIS] [--y AXIS]
    python -m toolbox codegen SCENARIO --out DIR [--method vpm+dob]
    python -m toolbox design SPEC.toml --out DIR
    python -m toolbox experiment SCENARIO --out DIR [--signal multisine|chirp] [--band F1,F2] [--period P]
    [--periods M] [--amplitude A] [--inject input|reference] [--seed S] [--velocity V] [--method M]
    python -m toolbox identify LOG.csv --out DIR [--order NB,NA] [--delay D] [--method frf|oe] [--period P]
    python -m toolbox learn SCENARIO --log LOG.csv --out DIR [--law LAW] [--state DIR]   (one offline ILC step)
    python -m toolbox machine SCENARIO [--ff u_ff.csv] --log OUT.csv [--seed S] [--dob]   (a machine's trial)
    python -m toolbox schema [--format md|json]   (every scenario table and key, from the declarations)
    python -m toolbox cache info|prune|clear [--max-mb MB]   (the compiled-loop cache on disk)
    python -m toolbox --compiled ...   (the rolled loop as generated C)
    python -m toolbox --plugin MODULE ...   (load a plugin's kinds first; repeatable; also VPMFF_PLUGINS)
    python -m toolbox --allow-import MODULE --allow-files DIR --max-memory MB ...   (trust; docs/trust.md)

SCENARIO is a built-in name (``list``) or a ``.toml`` file.  Bad input gives one
line ``error: ...`` on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from . import config
from .assembly.methods import parse_methods
from .assembly.validate import load_scenario
from .codegen import generate
from .core import jsonio, memory
from .core.registry import (
    controller_kind,
    controller_names,
    estimator_kind,
    estimator_names,
    feedforward_kind,
    feedforward_names,
    load_plugins,
    plant_kind,
    plant_names,
)
from .core.trust import untrusted
from .design import run_spec
from .errors import ScenarioError, ToolboxError
from .run.output import write_run
from .run.simulate import simulate
from .run.sweep import BUILTIN_SWEEPS, load_sweep, plot_sweep, run_sweep
from .scenario import builtin_scenario_names, read_scenario, read_toml
from .studies import STUDIES, get_study

__all__ = ["main"]


def _cmd_run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    methods = parse_methods(args.methods) if args.methods else [None]
    results = {}
    for m in methods:
        r = simulate(sc, m, estimator=args.estimator)
        results[r.method.name] = r
    out = Path(args.out) if args.out else Path("results") / sc.name
    paths = write_run(out, results, plot=not args.no_plot)
    width = max(len(n) for n in results)
    print(f"scenario {sc.name}: N = {sc.N} samples, Ts = {sc.Ts} s")
    print(f"{'method':<{width}}  {'rms_e':>11}  {'max_abs_e':>11}  {'rms_e>1s':>11}  {'max|u_ff|':>11}")
    for name, r in results.items():
        mt = r.metrics
        print(f"{name:<{width}}  {mt['rms_e']:11.4e}  {mt['max_abs_e']:11.4e}  {mt['rms_e_after_1s']:11.4e}"
              f"  {mt['max_abs_u_ff']:11.4e}")
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from .parts.estimators import IDENTIFICATION_DOCS
    from .parts.feedforward import INVERSE_DOCS
    from .parts.ilc import LAWS

    print("built-in scenarios (the paper's and the machines'):")
    for name in builtin_scenario_names():
        print(f"  {name:<15} {read_scenario(name).description}")
    print("studies (python -m toolbox study NAME):")
    for name, mod in STUDIES.items():
        print(f"  {name:<15} {mod.SUMMARY}")

    print("sweeps (python -m toolbox sweep NAME --out DIR):")
    for name in BUILTIN_SWEEPS:
        print(f"  {name:<23} {load_sweep(name).spec.get('description', '')}")
    for title, names, get in (("feedforward kinds (FF of FF[:INVERSE][+dob])", feedforward_names(), feedforward_kind),
                              ("estimators (--estimator)", estimator_names(), estimator_kind),
                              ("plant kinds ([plant] kind)", plant_names(), plant_kind),
                              ("controller kinds ([controller] kind)", controller_names(), controller_kind)):
        print(f"{title}:")
        for name in names:
            print(f"  {name:<15} {get(name).summary}")
    for title, docs in (("inverses (INVERSE of FF:INVERSE, or [method] inverse)", INVERSE_DOCS),
                        ("ILC laws (LAW of FF+ilc:LAW, or [ilc] law)", {k: v[0] for k, v in LAWS.items()}),
                        ("identification modes ([method] identification)", IDENTIFICATION_DOCS)):
        print(f"{title}:")
        for name, doc in docs.items():
            print(f"  {name:<15} {doc}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)   # validation imports nothing (toolbox.core.trust)
    sys.stdout.write(sc.to_toml(file_hashes=True))
    for where, path in untrusted(sc):
        top = path.split(":")[0].split(".")[0]
        print(f"note: {where} = {path!r} names code that is not trusted and was not imported; running this "
              f"scenario needs --allow-import {top}", file=sys.stderr)
    return 0


#: Options of ``study`` that a study takes when its module lists them in ``OPTIONS`` (the robustness study's).
STUDY_OPTIONS = ("draws", "seed", "workers", "dask", "estimator", "cases")


def _cmd_study(args: argparse.Namespace) -> int:
    mod = get_study(args.name)
    out = Path(args.out) if args.out else Path("results") / args.name
    options = {k: getattr(args, k) for k in STUDY_OPTIONS if getattr(args, k) is not None}
    allowed = getattr(mod, "OPTIONS", ())
    bad = [k for k in options if k not in allowed]
    if bad:
        raise ScenarioError(f"study {args.name}: --{bad[0]} is not one of its options; expected "
                            f"{', '.join('--' + k for k in allowed) or 'none (this study takes --out only)'}")
    mod.main(out, **options)
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    sw = load_sweep(args.sweep)
    print(f"sweep {sw.name}: {len(sw.points)} points x {len(sw.methods)} methods -> {args.out}", file=sys.stderr)
    info = run_sweep(sw, args.out, workers=args.workers, dask=args.dask, resume=args.resume)
    print(f"sweep {sw.name}: ran {info['ran']} points ({info['kept']} kept from before) in {info['seconds']:.1f} s, "
          f"{info['runs_per_second']:.2f} runs/s; wrote {args.out}/results.csv, sweep.json")
    if info["failed"]:   # the sweep finished; some runs did not (their rows say why; --resume runs them again)
        print(f"sweep {sw.name}: {info['failed']} run(s) failed (status = failed in results.csv; --resume retries "
              "them)", file=sys.stderr)
        return 3
    return 0


def _cmd_codegen(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    gen = generate(sc, args.out, args.method or sc.method.method_name, args.estimator)
    print(f"wrote {gen.directory}/vpmff_controller.h, vpmff_controller.c, controller_step.c/.h, harness.c "
          f"(state {gen.nx}, inputs {gen.nw}, parameters {gen.np_}, outputs {', '.join(gen.outputs)}); build with "
          f"cc -O2 -o harness harness.c vpmff_controller.c controller_step.c -lm")
    return 0


def _cmd_design(args: argparse.Namespace) -> int:
    path = Path(args.spec)
    spec = read_toml(path, "design spec")
    out = run_spec(spec, path.parent)
    r = out["result"]
    res = {"parameters": r.names, "initial": r.initial.tolist(), "optimum": r.optimum.tolist(),
           "train_before": r.train_before, "train_after": r.train_after, "test_before": r.test_before,
           "test_after": r.test_after, "max_pole_radius_after": r.radius_after,
           "max_pole_radius_after_test": r.test_radius_after, "ipopt_status": r.ipopt_status,
           "iterations": r.iterations, "outer": out.get("outer"), "spec": spec}
    d = Path(args.out)
    d.mkdir(parents=True, exist_ok=True)
    (d / "design.json").write_text(jsonio.dumps(res, indent=2, default=str) + "\n")
    def fmt(v):
        return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"

    print(f"design: {', '.join(r.names)} = {fmt(r.initial)} -> {fmt(r.optimum)} ({r.ipopt_status}, {r.iterations} "
          f"iterations); RMS e on train {fmt(r.train_before)} -> {fmt(r.train_after)}, held out "
          f"{fmt(r.test_before)} -> {fmt(r.test_after)}; max pole radius {r.radius_after:.6f} "
          f"(held out: {r.test_radius_after:.6f}); wrote {d}/design.json")
    return 0


def _cmd_experiment(args: argparse.Namespace) -> int:
    from .sysid.experiment import experiment
    from .sysid.identify import parse_count, parse_floats

    band = parse_floats(args.band, "--band", 2)
    velocity = parse_floats(args.velocity, "--velocity", 1)
    signal = {"signal": args.signal, "band": tuple(band) if band else None, "seed": parse_count(args.seed, "--seed")
              or 0, "period": parse_count(args.period, "--period") or 2048,
              "periods": parse_count(args.periods, "--periods") or 8,
              "amplitude": parse_floats(args.amplitude, "--amplitude", 1)[0] if args.amplitude else 1.0}
    if args.keep_reference and velocity:
        raise ToolboxError("--keep-reference and --velocity: give one (the scenario's reference, or r = V t)")
    ride = None if args.keep_reference else (velocity[0] if velocity else 0.0)
    lg, paths = experiment(args.scenario, args.out, inject=args.inject, velocity=ride, method=args.method, **signal)
    m = lg.meta
    band_txt = f"{m['band'][0]:.4g} .. {m['band'][1]:.4g} Hz" if m.get("band") else ""
    what = (f"multisine of {m['periods'] if 'periods' in m else signal['periods']} x {m['period']} samples, "
            f"{len(m['lines'])} lines" if m["signal"] == "multisine" else "log chirp")
    rms = {c: float((lg.column(c) ** 2).mean() ** 0.5) for c in ("u", "y", "w")}
    ref = "the scenario's reference" if ride is None else ("standstill" if ride == 0 else f"r = {ride:g} t")
    print(f"experiment on {m['scenario']}: {what} {band_txt}, injected at the {m['inject']}, on {ref}, {lg.N} "
          f"samples (Ts = {lg.Ts} s), RMS w {rms['w']:.4g}, u {rms['u']:.4g}, y {rms['y']:.4g}; wrote {paths[0]}, "
          f"{paths[1]}")
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
    import warnings

    from .sysid.identify import identify, parse_count, parse_order

    opts = {"order": parse_order(args.order), "delay": parse_count(args.delay, "--delay") or 0,
            "period": parse_count(args.period, "--period"), "integrators": parse_count(args.integrators,
                                                                                       "--integrators") or 0}
    with warnings.catch_warnings():   # each is one "warning:" line below (and in report.md)
        warnings.simplefilter("ignore")
        res = identify(args.log, args.out, method=args.method, continuous=args.continuous, **opts)
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    ft = res.fit
    print(f"identify: {res.frf.method}; {ft.method}: nb = {ft.nb}, na = {ft.na}, delay = {ft.delay}, "
          f"{ft.criterion['name']} = {ft.criterion['value']:.6g}, " + ("stable" if ft.stable else "UNSTABLE fit")
          + f"; wrote {', '.join(str(p) for p in res.paths.values())}")
    return 0


def _cmd_learn(args: argparse.Namespace) -> int:
    from .learning.files import learn_to_dir

    got, paths = learn_to_dir(args.scenario, args.log, args.out, law=args.law, state=args.state)
    gains = "" if got.theta_ff is None else "; theta_ff " + ", ".join(f"{k} = {v:.6g}" for k, v in
                                                                     got.theta_ff.items())
    print(f"learn ({got.law}) trial {got.state.trial}: RMS e {got.rms_e:.4g}, max |e| {got.max_abs_e:.4g}; "
          f"predicted next RMS e {got.predicted_rms_e:.4g} (on the model){gains}; wrote "
          f"{', '.join(str(p) for p in paths.values())}")
    return 0


def _cmd_machine(args: argparse.Namespace) -> int:
    from .learning.files import machine_to_log
    from .sysid.identify import parse_count

    lg, paths = machine_to_log(args.scenario, args.log, ff=args.ff, seed=parse_count(args.seed, "--seed"),
                               dob=args.dob)
    rms = float(((lg.r - lg.y) ** 2).mean() ** 0.5)
    print(f"machine {lg.meta['machine']}: {lg.N} samples, u_ff from {args.ff or 'none (0)'}"
          f"{', with the DOB' if args.dob else ''}, seed {lg.meta['seed']}: RMS e {rms:.4g} (as measured); wrote "
          f"{paths[0]}, {paths[1]}")
    return 0


def _cmd_schema(args: argparse.Namespace) -> int:
    from .core.sections import schema, schema_markdown

    sys.stdout.write(schema_markdown() if args.format == "md" else jsonio.dumps(schema(), indent=2) + "\n")
    return 0


def _cmd_plot_sweep(args: argparse.Namespace) -> int:
    print(f"wrote {plot_sweep(args.dir, args.metric, args.x, args.y)}")
    return 0


def _cmd_cache(args: argparse.Namespace) -> int:
    from .core import cache

    if args.action == "info":
        i = cache.info()
        print(f"cache folder: {i['folder']}" + ("" if i["exists"] else " (not created yet)"))
        print(f"libraries: {i['libraries']} ({i['files']} files), {i['bytes']} bytes (hard links counted once, "
              "records included)")
        print(f"bound: {i['max_bytes'] / 2**20:g} MB = {i['max_bytes']} bytes (from {i['max_from']})")
        if "owner_uid" in i:
            print(f"folder: owner uid {i['owner_uid']}, mode {i['mode']:#o}: " + ("refused" if i["problem"] else "ok"))
        if i["problem"]:
            print(f"error: {i['problem']}", file=sys.stderr)
            return 2
        return 0
    if args.action == "prune":
        r = cache.prune(None if args.max_mb is None else cache.parse_max_mb(args.max_mb, "--max-mb"))
        print(f"cache {cache.cache_dir()}: removed {r['removed']} libraries and {r['leftovers']} leftovers; "
              f"{r['bytes']} bytes of at most {r['max_bytes']}")
        return 0
    r = cache.clear()
    print(f"cache {cache.cache_dir()}: removed {r['removed']} libraries and {r['leftovers']} leftovers"
          + (f"; {r['busy']} being built by another process were left" if r["busy"] else ""))
    return 0


def _version_text() -> str:
    """``vpmff-toolbox X.Y.Z``, then the CasADi and python-control versions on a second line."""
    from importlib.metadata import PackageNotFoundError, version

    def of(pkg: str) -> str:
        try:
            return version(pkg)
        except PackageNotFoundError:
            return "not installed"

    return f"vpmff-toolbox {of('vpmff-toolbox')}\ncasadi {of('casadi')}, python-control {of('control')}"


def _run_epilog() -> str:
    """The method grammar, with the registered names and examples (``run --help``)."""
    from .parts.feedforward import INVERSES
    from .parts.ilc import ILC_LAWS

    return (
        "method grammar: FF[:INVERSE][+dob][+ilc[:LAW]]\n"
        f"  FF       a feedforward kind: {', '.join(feedforward_names())}\n"
        f"  INVERSE  the model inverse it uses: {', '.join(INVERSES)} (default: the scenario's [method] inverse)\n"
        "  +dob     with the disturbance observer (26)-(27) on the same model\n"
        f"  +ilc     learned over trials ([ilc] trials), LAW one of {', '.join(ILC_LAWS)} (default: [ilc] law);\n"
        "           ilc[:LAW] alone learns on no feedforward\n"
        "examples:\n"
        "  python -m toolbox run fig5b --methods none,fixed,fixed+dob,vpm+dob\n"
        "  python -m toolbox run fig5b --methods vpm+dob --estimator closed_form\n"
        "  python -m toolbox run fig5b --methods fixed:zpetc+dob,fixed+ilc:norm_optimal\n"
        "  python -m toolbox list     (every kind, estimator, inverse and law with one line each)")


class _Version(argparse.Action):
    """``--version``: :func:`_version_text` as it is (argparse's own action rewraps it onto one line)."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(_version_text())
        parser.exit()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m toolbox", description=__doc__.split("\n\n")[0])
    p.add_argument("--version", action=_Version, nargs=0,
                   help="print the toolbox's version, and CasADi's and python-control's, and exit")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (studies, trials, sweeps, identification, nlp; also VPMFF_QUIET=1)")
    p.add_argument("--compiled", action="store_true",
                   help="run the rolled loop as generated C (cached; falls back to the VM without a compiler)")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="import MODULE first: it registers estimators, feedforward or plant kinds (repeatable; also "
                        "the VPMFF_PLUGINS environment variable and the vpmff.plugins entry points)")
    p.add_argument("--allow-import", action="append", default=[], metavar="MODULE",
                   help="trust MODULE (and its submodules): a data file may name code in it, e.g. [plant.params] "
                        "ode = 'MODULE:function' (repeatable; also VPMFF_ALLOW_IMPORTS). Without it a data file "
                        "imports nothing (docs/trust.md)")
    p.add_argument("--allow-files", action="append", default=[], metavar="DIR",
                   help="a data file may name files under DIR, outside its own folder (repeatable; also "
                        "VPMFF_ALLOW_FILES)")
    p.add_argument("--max-memory", default=None, metavar="MB",
                   help="refuse a run estimated to need more than MB MiB (default: the memory available; also "
                        "VPMFF_MAX_MEMORY_MB)")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="simulate a scenario with one or more methods", epilog=_run_epilog(),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("scenario", help="built-in scenario name or .toml file")
    r.add_argument("--out", help="output directory (default results/NAME)")
    r.add_argument("--methods", help="comma-separated FF[:INVERSE][+dob][+ilc[:LAW]] names (default: the "
                                     "scenario's [method]; the grammar below)")
    r.add_argument("--estimator", help="seek | closed_form | qp | rls or a plugin's (default: the scenario's [method] "
                                       "estimator)")
    r.add_argument("--no-plot", action="store_true", help="skip the PNG")
    r.set_defaults(func=_cmd_run)
    lst = sub.add_parser("list", help="list built-in scenarios and studies")
    lst.set_defaults(func=_cmd_list)
    s = sub.add_parser("show", help="print a scenario as resolved TOML")
    s.add_argument("scenario")
    s.set_defaults(func=_cmd_show)
    st = sub.add_parser("study", help="run a study (see list)")
    st.add_argument("name")
    st.add_argument("--out", help="output directory (default results/NAME)")
    st.add_argument("--draws", type=int, help="robustness: draws per case (default 100000)")
    st.add_argument("--seed", type=int, help="robustness: the seed of the draws (default 0)")
    st.add_argument("--workers", type=int, help="robustness: local processes (default: all cores)")
    st.add_argument("--dask", help="robustness: a dask.distributed scheduler address instead")
    st.add_argument("--estimator", help="robustness: the VPM's estimator (default seek)")
    st.add_argument("--cases", help="robustness: comma-separated cases (default fig5a,...,fig5e)")
    st.set_defaults(func=_cmd_study)
    sw = sub.add_parser("sweep", help="run a sweep (built-in name or .toml) into a resumable table")
    sw.add_argument("sweep")
    sw.add_argument("--out", required=True, help="output directory (results.csv, sweep.json)")
    sw.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    sw.add_argument("--dask", default=None, help="dask.distributed scheduler address, e.g. tcp://127.0.0.1:8786")
    sw.add_argument("--resume", action="store_true", help="run only the points missing from --out")
    sw.set_defaults(func=_cmd_sweep)
    cg = sub.add_parser("codegen", help="write the per-sample controller as C (.c/.h, a harness)")
    cg.add_argument("scenario")
    cg.add_argument("--out", required=True)
    cg.add_argument("--method", default=None, help="default: the scenario's [method] (e.g. vpm+dob)")
    cg.add_argument("--estimator", default=None)
    cg.set_defaults(func=_cmd_codegen)
    de = sub.add_parser("design", help="tune smooth design parameters by IPOPT over training scenarios")
    de.add_argument("spec")
    de.add_argument("--out", required=True)
    de.set_defaults(func=_cmd_design)
    ex = sub.add_parser("experiment", help="a closed-loop identification experiment on a scenario's plant "
                                           "(toolbox.sysid): log.csv, log.json")
    ex.add_argument("scenario")
    ex.add_argument("--out", required=True, help="output directory (log.csv, log.json)")
    ex.add_argument("--signal", choices=("multisine", "chirp"), default="multisine")
    ex.add_argument("--band", default=None, help="F1,F2 [Hz] (default: 1 / (P Ts) .. 0.25 / Ts)")
    ex.add_argument("--period", default=None, help="P: samples a period (default 2048)")
    ex.add_argument("--periods", default=None, help="M: periods (default 8; the chirp lasts M P samples)")
    ex.add_argument("--amplitude", default=None, help="A: the multisine's RMS, the chirp's peak (default 1)")
    ex.add_argument("--inject", choices=("input", "reference"), default="input",
                    help="where w enters: the plant input (u = C[e] + u_ff + w, default) or the reference")
    ex.add_argument("--seed", default=None, help="the multisine's phases (default 0)")
    ex.add_argument("--velocity", default=None, help="V: ride on a constant-velocity move r = V t (default 0: "
                                                     "standstill, r = 0)")
    ex.add_argument("--keep-reference", action="store_true", help="ride on the scenario's own reference instead")
    ex.add_argument("--method", default="none", help="the method the loop runs (default none: the controller)")
    ex.set_defaults(func=_cmd_experiment)
    idf = sub.add_parser("identify", help="a plant model from an experiment's log (toolbox.sysid): FRF, fit, "
                                          "model.toml, report")
    idf.add_argument("log", help="log.csv (t, u, y; r, u_ff, w where present; log.json beside it read)")
    idf.add_argument("--out", required=True, help="output directory (model.toml, frf.csv, report.md, fit.png, "
                                                  "manifest.json)")
    idf.add_argument("--order", default=None, help="NB,NA: degrees of B and A in z, NB < NA (default: selected by "
                                                   "MDL)")
    idf.add_argument("--delay", default=None, help="D: samples of pure delay, folded into num/den (default 0)")
    idf.add_argument("--method", default="frf", help="frf (fit the FRF, default) or oe (output error in time)")
    idf.add_argument("--period", default=None, help="P: the period in samples (default: log.json's; none: Welch)")
    idf.add_argument("--integrators", default=None, help="poles fixed at z = 1, counted in NA (default 0)")
    idf.add_argument("--continuous", action="store_true", help="fit a continuous model sampled by ZOH (--order in "
                                                               "s)")
    idf.set_defaults(func=_cmd_identify)
    le = sub.add_parser("learn", help="one offline ILC step from a trial's log: the next u_ff (toolbox.learn)")
    le.add_argument("scenario", help="the learner's scenario (model, controller, [ilc]; no [reference] needed)")
    le.add_argument("--log", required=True, help="the trial's log.csv (t, r, y, u_ff; log format)")
    le.add_argument("--out", required=True, help="output directory (u_ff.csv, report.md, state/, manifest.json)")
    le.add_argument("--law", default=None, help="inverse, ptype, norm_optimal or bf (default: the scenario's "
                                                "[ilc] law, else inverse)")
    le.add_argument("--state", default=None, help="the previous call's DIR/state (none: the first trial)")
    le.set_defaults(func=_cmd_learn)
    ma = sub.add_parser("machine", help="one trial of the scenario's true plant in its own process; a log")
    ma.add_argument("scenario")
    ma.add_argument("--ff", default=None, help="u_ff.csv: the feedforward to apply (default none: u_ff = 0)")
    ma.add_argument("--log", required=True, help="the log to write: OUT.csv (and OUT.json)")
    ma.add_argument("--seed", default=None, help="the noise's seed this trial (default: the scenario's)")
    ma.add_argument("--dob", action="store_true", help="with the DOB: u = C[e] + u_ff + u_d")
    ma.set_defaults(func=_cmd_machine)
    sc = sub.add_parser("schema", help="every table and key of a scenario file, with type, default and doc")
    sc.add_argument("--format", choices=("md", "json"), default="md")
    sc.set_defaults(func=_cmd_schema)
    ps = sub.add_parser("plot-sweep", help="heatmap of a metric over two sweep axes, one panel per method")
    ps.add_argument("dir")
    ps.add_argument("--metric", default="rms_e")
    ps.add_argument("--x", default=None)
    ps.add_argument("--y", default=None)
    ps.set_defaults(func=_cmd_plot_sweep)
    ca = sub.add_parser("cache", help="the compiled-loop cache on disk: info, prune (to its size bound) or clear")
    ca.add_argument("action", choices=("info", "prune", "clear"))
    ca.add_argument("--max-mb", default=None, help="prune: the bound in MB (default VPMFF_CACHE_MAX_MB, or "
                                                   "toolbox.core.cache.DEFAULT_MAX_MB)")
    ca.set_defaults(func=_cmd_cache)
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as one line on stderr, ``warning: Category: message`` (not Python's file:line and source)."""
    print(f"warning: {category.__name__}: {message}", file=sys.stderr if file is None else file)


def main(argv: Sequence[str] | None = None) -> int:
    import warnings

    args = _parser().parse_args(argv)
    shown = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        return _main(args)
    finally:   # main() also runs in-process (tests, notebooks): Python's own format back
        warnings.showwarning = shown


def _main(args: argparse.Namespace) -> int:
    try:
        plugins = load_plugins(args.plugin)
    except ImportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if plugins:  # and in sweep worker processes, which import the same modules
        os.environ["VPMFF_PLUGINS"] = ",".join(plugins)
    if args.compiled:
        os.environ["VPMFF_COMPILED"] = "1"  # sweep worker processes inherit it
    if args.quiet:
        os.environ["VPMFF_QUIET"] = "1"   # and so do they this
    # trust and the memory bound through the environment, so that sweep worker processes inherit them
    for name, values, sep in (("VPMFF_ALLOW_IMPORTS", args.allow_import, ","),
                              ("VPMFF_ALLOW_FILES", [str(Path(d).resolve()) for d in args.allow_files], os.pathsep)):
        if values:
            os.environ[name] = sep.join([*values, *filter(None, [os.environ.get(name, "")])])
    try:
        if args.max_memory is not None:
            memory.parse_mb(args.max_memory, "--max-memory")
            os.environ["VPMFF_MAX_MEMORY_MB"] = args.max_memory
        memory.limit()   # a bad --max-memory / VPMFF_MAX_MEMORY_MB is refused before any work
        with config.use(compiled=True if args.compiled else None):
            return args.func(args)
    except ToolboxError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # unwritable output directory and the like
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""The per-sample controller as C: what would run on a servo drive.

:func:`controller_loop` takes the blocks the simulator uses (:func:`toolbox.run.simulate.build_loop`)
and removes the plant: the measured output ``y_meas(k)`` becomes an input.  What is left is the
controller of Fig. 3: the identification system QS, the estimator (the seek with its N_max
unrolled steps), theta_m = Q[theta_hat], F(z, theta), the DOB, the PD and the actuator limits.
:func:`generate` writes it as C with CasADi's code generator, plus a documented wrapper and a
tiny harness:

``vpmff_controller.h`` / ``vpmff_controller.c``
    ``vpmff_init(&c)`` sets the initial state and the scenario's parameters;
    ``vpmff_step(&c, w, out)`` runs one sample: it reads the input vector ``w`` (layout in the
    header: the reference window r(k..k+p), y_meas(k), the seek's m tested values as fractions
    of the bound range), writes ``out`` (u(k) and the other signals named in the header) and
    advances the state.  No allocation, no I/O; the work arrays are static.
``controller_step.c``
    CasADi's generated code of the sample function (included by the wrapper).
``harness.c``
    ``harness IN OUT [REPEAT]`` reads N x NW doubles, writes N x NOUT doubles, and with
    REPEAT > 0 prints the mean time per step in ns.

The seek's random restarts are inputs (the fractions the simulator draws from its seeded
generator), so the C controller and the Python simulation see the same numbers.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .assembly.assemble import build_loop, resolve_method
from .core.blocks import Block, Sum
from .core.loop import Loop
from .errors import SimulationError

__all__ = ["Measurement", "controller_loop", "GeneratedController", "generate", "replay_inputs", "compile_harness"]

_CONTROLLER_OUTPUTS = ("u", "u_fb", "u_ff", "u_d", "theta_hat", "theta_m", "phi", "estimator_steps", "u_cmd")
#: The multi-parameter VPM's per-parameter estimates and diagnostics (toolbox.parts.mvpm).
_MVPM_OUTPUT_PREFIXES = ("theta_hat_", "theta_m_", "mvpm_")


@dataclass(frozen=True)
class Measurement(Block):
    """The measured plant output as an input of the controller (``y_meas``)."""

    name: str = "plant"

    def exogenous(self):
        return {"y_meas": 1}


def controller_loop(scenario, method: str = "vpm+dob", estimator: str | None = None) -> Loop:
    """The simulator's blocks for ``method`` without the plant (the block named ``plant``, whatever its
    kind): y_meas(k) is an input."""
    if resolve_method(scenario, method).kind.reads_true_theta:
        raise SimulationError(f"codegen: method {method!r} is one of the oracle references, which read the true "
                              "theta, which no controller has")
    full = build_loop(scenario, method, estimator)
    blocks: list[Block] = []
    for b in full.blocks:
        if b.name == "plant":
            blocks.append(Measurement())
        elif isinstance(b, Sum) and b.name == "error":  # the true error needs the true y: not a controller's
            continue
        else:
            blocks.append(b)
    record = tuple(r for r in _CONTROLLER_OUTPUTS if r in full.record) + tuple(
        r for r in full.record if r.startswith(_MVPM_OUTPUT_PREFIXES))
    return Loop(tuple(blocks), record)


@dataclass(frozen=True)
class GeneratedController:
    """Paths and layout of a generated controller."""

    directory: Path
    nx: int
    nw: int
    np_: int
    outputs: tuple[str, ...]
    inputs: dict  # name -> (offset, size)

    @property
    def header(self) -> Path:
        return self.directory / "vpmff_controller.h"


def _c_array(values: np.ndarray) -> str:
    return "{" + ", ".join(repr(float(v)) for v in np.atleast_1d(values)) + "}" if np.size(values) else "{0}"


def generate(scenario, out: str | Path, method: str = "vpm+dob", estimator: str | None = None) -> GeneratedController:
    """Write the controller of ``scenario`` / ``method`` as C into ``out`` (module docstring)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    loop = controller_loop(scenario, method, estimator)
    F = loop.step()
    fn = ca.Function("controller_step", [F.sx_in(i) for i in range(3)], F.call([F.sx_in(i) for i in range(3)]),
                     ["x", "w", "p"], ["x_next", "out"])
    cg = ca.CodeGenerator("controller_step.c", {"with_header": True, "casadi_int": "long long int"})
    cg.add(fn)
    cg.generate(str(out) + os.sep)
    nx, nw, npar, nout = fn.size1_in(0), fn.size1_in(1), fn.size1_in(2), fn.size1_out(1)
    inputs = {k: (sl.start, sl.stop - sl.start) for k, sl in loop.exo_index.items()}
    x0, p = loop.pack_x0(), loop.pack_params()
    sz_arg, sz_res, sz_iw, sz_w = fn.sz_arg(), fn.sz_res(), fn.sz_iw(), fn.sz_w()
    defs = "\n".join(f"#define VPMFF_IN_{k.upper()} {off}   /* {n} value(s) */" for k, (off, n) in inputs.items())
    outs = "\n".join(f"#define VPMFF_OUT_{k.upper()} {i}" for i, k in enumerate(loop.record))
    header = f"""/* vpmff_controller.h: the VPM feedforward controller of scenario {scenario.name!r}, method {method!r}.
 * Generated by `python -m toolbox codegen` (toolbox.codegen); do not edit.
 *
 *   vpmff_controller c;
 *   vpmff_init(&c);                    initial state, and the scenario's parameters in c.p
 *   every sample (Ts = {scenario.Ts} s):
 *     w[VPMFF_IN_R_WINDOW + i] = r(k + i), i = 0..{inputs['r_window'][1] - 1}  (the reference and its preview)
 *     w[VPMFF_IN_Y_MEAS]       = the measured output y(k)
 *     w[VPMFF_IN_SEEK_CANDIDATES + i] = the seek's tested values as fractions of the bounds (if present)
 *     vpmff_step(&c, w, out);            out[VPMFF_OUT_U] is the plant input u(k)
 */
#ifndef VPMFF_CONTROLLER_H
#define VPMFF_CONTROLLER_H

#define VPMFF_NX {nx}
#define VPMFF_NW {nw}
#define VPMFF_NP {npar}
#define VPMFF_NOUT {nout}
{defs}
{outs}

typedef struct {{
    double x[VPMFF_NX > 0 ? VPMFF_NX : 1];   /* the controller's state (filters, estimator, DOB) */
    double p[VPMFF_NP > 0 ? VPMFF_NP : 1];   /* design parameters: coefficients, bounds, seek settings */
}} vpmff_controller;

void vpmff_init(vpmff_controller* c);
/* One sample; returns 0 on success. */
int vpmff_step(vpmff_controller* c, const double w[VPMFF_NW], double out[VPMFF_NOUT]);

#endif
"""
    source = f"""/* vpmff_controller.c: wrapper of the CasADi-generated controller_step (see vpmff_controller.h). */
#include <string.h>
#include "vpmff_controller.h"
#include "controller_step.h"

static const double VPMFF_X0[] = {_c_array(x0)};
static const double VPMFF_P[] = {_c_array(p)};

void vpmff_init(vpmff_controller* c) {{
    memcpy(c->x, VPMFF_X0, sizeof(double) * VPMFF_NX);
    memcpy(c->p, VPMFF_P, sizeof(double) * VPMFF_NP);
}}

int vpmff_step(vpmff_controller* c, const double w[VPMFF_NW], double out[VPMFF_NOUT]) {{
    static const double* arg[{max(sz_arg, 3)}];
    static double* res[{max(sz_res, 2)}];
    static long long int iw[{max(sz_iw, 1)}];
    static double work[{max(sz_w, 1)}];
    double x_next[VPMFF_NX > 0 ? VPMFF_NX : 1];
    arg[0] = c->x; arg[1] = w; arg[2] = c->p;
    res[0] = x_next; res[1] = out;
    int flag = controller_step(arg, res, iw, work, 0);
    memcpy(c->x, x_next, sizeof(double) * VPMFF_NX);
    return flag;
}}
"""
    harness = """/* harness.c: run the generated controller over recorded inputs.  harness IN OUT [REPEAT] */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "vpmff_controller.h"

int main(int argc, char** argv) {
    if (argc < 3) { fprintf(stderr, "usage: %s IN OUT [REPEAT]\\n", argv[0]); return 2; }
    FILE* fi = fopen(argv[1], "rb");
    if (!fi) { perror(argv[1]); return 2; }
    fseek(fi, 0, SEEK_END); long bytes = ftell(fi); fseek(fi, 0, SEEK_SET);
    long n = bytes / (long)(sizeof(double) * VPMFF_NW);
    double* w = malloc(sizeof(double) * VPMFF_NW * (n > 0 ? n : 1));
    double* out = malloc(sizeof(double) * VPMFF_NOUT * (n > 0 ? n : 1));
    if (fread(w, sizeof(double) * VPMFF_NW, n, fi) != (size_t)n) { fprintf(stderr, "short read\\n"); return 2; }
    fclose(fi);
    vpmff_controller c;
    vpmff_init(&c);
    for (long k = 0; k < n; ++k) vpmff_step(&c, w + k * VPMFF_NW, out + k * VPMFF_NOUT);
    FILE* fo = fopen(argv[2], "wb");
    fwrite(out, sizeof(double) * VPMFF_NOUT, n, fo);
    fclose(fo);
    int repeat = argc > 3 ? atoi(argv[3]) : 0;
    if (repeat > 0) {
        struct timespec t0, t1;
        double best = 1e30;
        for (int r = 0; r < repeat; ++r) {
            vpmff_init(&c);
            clock_gettime(CLOCK_MONOTONIC, &t0);
            for (long k = 0; k < n; ++k) vpmff_step(&c, w + k * VPMFF_NW, out + k * VPMFF_NOUT);
            clock_gettime(CLOCK_MONOTONIC, &t1);
            double ns = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / (double)n;
            if (ns < best) best = ns;
        }
        printf("%.1f ns per step (best of %d passes over %ld samples)\\n", best, repeat, n);
    }
    free(w); free(out);
    return 0;
}
"""
    (out / "vpmff_controller.h").write_text(header)
    (out / "vpmff_controller.c").write_text(source)
    (out / "harness.c").write_text(harness)
    return GeneratedController(out, nx, nw, npar, loop.record, inputs)


def replay_inputs(result, gen: GeneratedController) -> np.ndarray:
    """The controller's input vectors w(k), shape (N, NW), from a simulation of the same scenario and method."""
    sim_loop = result.loop
    W = sim_loop.pack_signals(result.scenario.N).T  # the simulator's exogenous inputs, sample by sample
    out = np.zeros((result.scenario.N, gen.nw))
    idx = sim_loop.exo_index
    for name, (off, n) in gen.inputs.items():
        if name == "y_meas":
            out[:, off] = result.signals["y_meas"]
        else:
            out[:, off:off + n] = W[:, idx[name]]
    return out


def compile_harness(gen: GeneratedController, cc: str | None = None, flags: Sequence[str] = ("-O2", "-ffp-contract=off")
                    ) -> Path:
    """Compile the harness with the system C compiler; returns the executable."""
    cc = cc or os.environ.get("CC") or next((c for c in ("cc", "gcc", "clang") if shutil.which(c)), None)
    if cc is None:
        raise SimulationError("codegen: no C compiler found (set CC, or install cc/gcc/clang)")
    exe = gen.directory / "harness"
    d = gen.directory
    proc = subprocess.run([cc, *flags, "-o", str(exe), str(d / "harness.c"), str(d / "vpmff_controller.c"),
                           str(d / "controller_step.c"), "-lm"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SimulationError(f"codegen: compiling the harness failed: {proc.stderr.strip()[:500]}")
    return exe

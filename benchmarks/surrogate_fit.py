"""Held-out accuracy and cost of the Chebyshev surrogate of NeuralFoil at NACA 4412.

    .venv/bin/python benchmarks/surrogate_fit.py [--task perching] [--out reports]

Fits NACA 4412 on the task's envelope (its Chebyshev node grid) at the task's default
degrees and at a few other degree pairs, and measures the error against the `neuralfoil`
package on a held-out 40 x 40 grid of cell centres inside the envelope (uniform in alpha
and in log10 Re, so no held-out point is a fitting node or on the envelope's edge).
Errors are reported for the raw polynomial (gate off) and for the blended surrogate
(`surrogate.evaluate`, what the OCP uses). Writes <out>/surrogate_fit.md and
<out>/surrogate_fit.png.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path

# One thread per process on the shared machine, unless the caller says otherwise.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from codesign import geometry  # noqa: E402
from codesign.aero import neuralfoil_jax as nfj  # noqa: E402
from codesign.aero import surrogate as sg  # noqa: E402
from codesign.aero.backend import NUMPY  # noqa: E402
from codesign.task import load_task  # noqa: E402

DEGREES = [(8, 4), (12, 6), (16, 12), (20, 12), (25, 25)]
N_GRID = 40
THRESHOLDS = {"rms_cl": 0.03, "rms_rel_cd": 0.10, "rms_cm": 0.01}
NO_GATE = 1e9          # gate slope for which the gate is exactly 1 strictly inside the range
PLOT_RE = (1e3, 1e4, 1e5)
N_TIMING = 5


def held_out_grid(env: sg.Envelope, n: int = N_GRID) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres of an n x n uniform grid in (alpha_deg, log10 Re); flattened."""
    u = (np.arange(n) + 0.5) / n
    alpha = env.alpha_min_deg + (env.alpha_max_deg - env.alpha_min_deg) * u
    log_re = env.log_re_min + (env.log_re_max - env.log_re_min) * u
    a, lr = np.meshgrid(alpha, log_re, indexing="ij")
    return a.ravel(), 10.0 ** lr.ravel()


def neuralfoil_reference(alpha_deg: np.ndarray, re: np.ndarray, model_size: str,
                         design: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The `neuralfoil` package's CL, CD, CM, confidence for `design` (default NACA 4412)."""
    import neuralfoil

    design = geometry.NACA4412 if design is None else design
    out = neuralfoil.get_aero_from_kulfan_parameters(
        geometry.to_kulfan_dict(design), alpha=alpha_deg, Re=re, model_size=model_size)
    return {k: np.asarray(out[k], dtype=float) for k in ("CL", "CD", "CM", "analysis_confidence")}


def errors(pred: tuple, ref: dict[str, np.ndarray]) -> dict[str, float]:
    cl, cd, cm = (np.asarray(c, dtype=float) for c in pred)
    d_cl, d_cd, d_cm = cl - ref["CL"], cd - ref["CD"], cm - ref["CM"]
    rel_cd = d_cd / ref["CD"]
    return {
        "rms_cl": float(np.sqrt(np.mean(d_cl ** 2))),
        "rms_rel_cd": float(np.sqrt(np.mean(rel_cd ** 2))),
        "rms_cm": float(np.sqrt(np.mean(d_cm ** 2))),
        "max_cl": float(np.max(np.abs(d_cl))),
        "max_cd": float(np.max(np.abs(d_cd))),
        "max_rel_cd": float(np.max(np.abs(rel_cd))),
        "max_cm": float(np.max(np.abs(d_cm))),
    }


def timed_fit(design: np.ndarray, env: sg.Envelope, spec: sg.SurrogateSpec) -> tuple[np.ndarray, float, float, float]:
    """Fit once to jit-compile, then N_TIMING timed fits. Returns W, compile wall s,
    min CPU s and min wall s per fit."""
    t0 = time.perf_counter()
    W = sg.fit(design, env, spec).block_until_ready()
    compile_s = time.perf_counter() - t0
    cpu, wall = [], []
    for _ in range(N_TIMING):
        c0, w0 = time.process_time(), time.perf_counter()
        sg.fit(design, env, spec).block_until_ready()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return np.asarray(W), compile_s, min(cpu), min(wall)


def _ok(e: dict[str, float]) -> str:
    return "yes" if all(e[k] <= v for k, v in THRESHOLDS.items()) else "no"


def table(rows: list[dict], default: tuple[int, int]) -> list[str]:
    head = ("| degrees (alpha, Re) | coeffs | fit CPU s | "
            "poly RMS CL | poly RMS rel CD | poly RMS CM | poly max abs CL | poly max abs CD | "
            "poly max rel CD | poly max abs CM | poly meets | "
            "blend RMS CL | blend RMS rel CD | blend RMS CM | blend max abs CL | blend max abs CM | blend meets | "
            "edge-gate RMS CL | edge-gate RMS CM |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        p, b, e = r["poly"], r["blend"], r["edge"]
        tag = f"({r['degrees'][0]}, {r['degrees'][1]})" + (" **task**" if r["degrees"] == default else "")
        lines.append(
            f"| {tag} | {r['n_coefficients']} | {r['cpu_s']:.4f} | "
            f"{p['rms_cl']:.4f} | {p['rms_rel_cd']:.4f} | {p['rms_cm']:.4f} | {p['max_cl']:.3f} | "
            f"{p['max_cd']:.4f} | {p['max_rel_cd']:.3f} | {p['max_cm']:.4f} | {_ok(p)} | "
            f"{b['rms_cl']:.4f} | {b['rms_rel_cd']:.4f} | {b['rms_cm']:.4f} | {b['max_cl']:.3f} | "
            f"{b['max_cm']:.4f} | {_ok(b)} | {e['rms_cl']:.4f} | {e['rms_cm']:.4f} |")
    return lines


def plot(path: Path, W: np.ndarray, env: sg.Envelope, spec: sg.SurrogateSpec, title: str) -> None:
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5), constrained_layout=True)
    colors = ("tab:blue", "tab:orange", "tab:green")
    names = ("CL", "CD", "CM")
    a_in = np.linspace(env.alpha_min_deg, env.alpha_max_deg, 401)
    a_out = np.linspace(-90.0, 90.0, 721)
    for re, col in zip(PLOT_RE, colors):
        ref_in = neuralfoil_reference(a_in, np.full_like(a_in, re), spec.model_size)
        ref_out = neuralfoil_reference(a_out, np.full_like(a_out, re), spec.model_size)
        s_in = sg.evaluate(W, np.deg2rad(a_in), np.full_like(a_in, re), env, spec)
        s_out = sg.evaluate(W, np.deg2rad(a_out), np.full_like(a_out, re), env, spec)
        for k, name in enumerate(names):
            ax = axes[0, k]
            ax.plot(a_in, ref_in[name], "-", color=col, lw=1.6, label=f"NeuralFoil, Re={re:.0e}")
            ax.plot(a_in, s_in[k], "--", color=col, lw=1.6, label=f"surrogate, Re={re:.0e}")
            ax = axes[1, k]
            ax.plot(a_out, ref_out[name], "-", color=col, lw=0.8, alpha=0.45)
            ax.plot(a_out, s_out[k], "--", color=col, lw=1.6, label=f"blended surrogate, Re={re:.0e}")
    plate = [np.asarray(c) for c in sg.glider.flat_plate(np.deg2rad(a_out))]
    for k, name in enumerate(names):
        axes[1, k].plot(a_out, plate[k], ":", color="k", lw=1.4, label="flat plate")
        for row in (0, 1):
            ax = axes[row, k]
            ax.set_xlabel("alpha (deg)")
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
        axes[1, k].axvspan(env.alpha_min_deg, env.alpha_max_deg, color="0.85", zorder=0,
                           label="fitted alpha range")
        for edge in (env.alpha_min_deg - spec.gate_margin_deg, env.alpha_max_deg + spec.gate_margin_deg):
            axes[1, k].axvline(edge, color="0.4", lw=0.8, ls="-.",
                               label="gate = 0.5" if edge > 0 else None)
        axes[1, k].set_xlim(-90, 90)
        axes[0, k].set_xlim(env.alpha_min_deg, env.alpha_max_deg)
    axes[0, 1].set_yscale("log")
    axes[0, 0].set_title("inside the envelope: NeuralFoil (solid) vs surrogate (dashed)")
    axes[1, 0].set_title("alpha in [-90, 90] deg: tanh hand-over to the flat plate\n"
                         "(faint solid: NeuralFoil, outside its training range)")
    axes[0, 0].legend(fontsize=7, ncol=2)
    axes[1, 1].legend(fontsize=7)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="perching", help="task name or path (default perching)")
    ap.add_argument("--out", default="reports", help="output directory (default reports)")
    args = ap.parse_args(argv)

    task = load_task(args.task)
    env, spec0 = task.envelope, task.surrogate
    default = (spec0.degree_alpha, spec0.degree_re)
    degrees = [default] + [d for d in DEGREES if d != default]
    # Load the weights outside any jit trace: neuralfoil_jax.load_model is lru_cached and
    # would otherwise cache tracers from the first fit's trace (breaks the second spec).
    nfj.load_model(spec0.model_size)

    alpha_deg, re = held_out_grid(env)
    ref = neuralfoil_reference(alpha_deg, re, spec0.model_size)
    design = np.asarray(geometry.NACA4412, dtype=float)
    jax_ref = nfj.aero_numpy(design, alpha_deg, re, model_size=spec0.model_size)
    port_err = max(float(np.max(np.abs(jax_ref[k] - ref[k]))) for k in ("CL", "CD", "CM"))

    rows = []
    for da, dr in degrees:
        spec = replace(spec0, degree_alpha=da, degree_re=dr)
        W, compile_s, cpu_s, wall_s = timed_fit(design, env, spec)
        a_rad = np.deg2rad(alpha_deg)
        poly = errors(sg.evaluate(W, a_rad, re, env, replace(spec, gate_slope=NO_GATE)), ref)
        blend = errors(sg.evaluate(W, a_rad, re, env, spec), ref)
        edge = errors(sg.evaluate(W, a_rad, re, env, replace(spec, gate_margin_deg=0.0)), ref)
        rows.append({"degrees": (da, dr), "n_coefficients": spec.n_coefficients, "W": W,
                     "compile_s": compile_s, "cpu_s": cpu_s, "wall_s": wall_s,
                     "poly": poly, "blend": blend, "edge": edge})
        print(f"({da:2d},{dr:2d}) fit CPU {cpu_s:.4f} s (wall {wall_s:.4f} s, first call {compile_s:.2f} s) | "
              f"poly RMS CL {poly['rms_cl']:.4f} relCD {poly['rms_rel_cd']:.4f} CM {poly['rms_cm']:.4f} "
              f"max CL {poly['max_cl']:.3f} CM {poly['max_cm']:.4f} | "
              f"blend RMS CL {blend['rms_cl']:.4f} relCD {blend['rms_rel_cd']:.4f} CM {blend['rms_cm']:.4f}",
              flush=True)

    rows_sorted = sorted(rows, key=lambda r: r["degrees"])
    lines = table(rows_sorted, default)
    print()
    print("\n".join(lines))

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    W_default = rows[0]["W"]
    png = out / "surrogate_fit.png"
    plot(png, W_default, env, spec0,
         f"NACA 4412, task '{task.name}', degrees {default}, NeuralFoil {spec0.model_size}")

    d = rows[0]
    cmd = " ".join([".venv/bin/python", "benchmarks/surrogate_fit.py", *map(shlex.quote, sys.argv[1:])])
    conf = ref["analysis_confidence"]
    gate_edge = float(sg.gate(env.alpha_max, env, spec0.gate_slope, NUMPY, spec0.gate_margin_deg))
    md = [
        "# Surrogate fit error (NACA 4412)",
        "",
        f"- date: {dt.datetime.now(dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- command: `{cmd}`",
        f"- task: `{task.name}` ({task.path}), fingerprint `{task.fingerprint()}`",
        f"- envelope: alpha in [{env.alpha_min_deg:g}, {env.alpha_max_deg:g}] deg, "
        f"Re in [{env.re_min:g}, {env.re_max:g}] (log10-spaced), fit on {env.n_alpha} x {env.n_re} "
        "Chebyshev-Gauss nodes",
        f"- NeuralFoil model size: `{spec0.model_size}`; gate slope {spec0.gate_slope:g} /rad",
        f"- held-out set: {N_GRID} x {N_GRID} cell centres, uniform in alpha and log10 Re, inside the "
        f"envelope; reference = `neuralfoil.get_aero_from_kulfan_parameters` "
        f"(JAX port differs by at most {port_err:.1e} there); mean NeuralFoil confidence "
        f"{conf.mean():.3f} (min {conf.min():.3f})",
        f"- thresholds: RMS CL <= {THRESHOLDS['rms_cl']}, RMS relative CD <= {THRESHOLDS['rms_rel_cd']}, "
        f"RMS CM <= {THRESHOLDS['rms_cm']}",
        f"- fit CPU time: min over {N_TIMING} calls after jit warm-up (NeuralFoil on "
        f"{env.n_alpha * env.n_re} nodes + projection), `time.process_time`; "
        f"machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"OMP/XLA single-threaded unless overridden; python {platform.python_version()}",
        f"- task default {default}: fit CPU {d['cpu_s']:.4f} s (wall {d['wall_s']:.4f} s; first call with "
        f"compilation {d['compile_s']:.2f} s)",
        "",
        "`poly` = the fitted polynomial alone (gate off); `blend` = `surrogate.evaluate`, the tanh-gated",
        f"blend with the flat plate that the OCP uses (gate margin {spec0.gate_margin_deg:g} deg: the gate "
        f"is 0.5 at alpha = +-{env.alpha_max_deg + spec0.gate_margin_deg:g} deg and "
        f"{gate_edge:.4f} at the envelope's edges); `edge-gate` = the same blend with margin 0, as in",
        f"the paper code (gate 0.5 on the envelope's edges, < 0.9 within "
        f"{np.rad2deg(np.arctanh(0.8) / spec0.gate_slope):.1f} deg of them). The fit's CPU time hardly",
        "depends on the degrees: it is the NeuralFoil network on the node grid; the projection is",
        "two small matrix products.",
        "",
        *lines,
        "",
        "![surrogate fit](surrogate_fit.png)",
        "",
    ]
    (out / "surrogate_fit.md").write_text("\n".join(md))
    print(f"\nwrote {out / 'surrogate_fit.md'} and {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

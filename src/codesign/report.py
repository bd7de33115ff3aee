"""Tables and figures from saved run data alone (never from the evaluator).

Input: ``<out>/runs/<task>/<strategy>/seed<k>/{result.json, trace.csv}`` as the runner
writes them. Output in ``<out>``: ``results.md``, ``results.csv`` (one row per run),
``evaluations.csv`` (every evaluation of every run), and PNG figures.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from . import geometry

PAPER_ORDER = ["fixed", "sequential", "evolutionary", "cmaes", "nested"]
TASKS = ["perching", "landing"]


def load_runs(out: Path) -> list[dict[str, Any]]:
    """Every run's result.json under out/runs, with its trace rows attached."""
    runs = []
    for path in sorted((out / "runs").glob("*/*/seed*/result.json")):
        r = json.loads(path.read_text())
        trace = path.parent / "trace.csv"
        r["trace"] = list(csv.DictReader(trace.open())) if trace.is_file() else []
        r["dir"] = str(path.parent)
        runs.append(r)
    return runs


def _paper_numbers() -> dict[str, dict[str, float]]:
    import tomllib

    from .task import TASKS_DIR
    out = {}
    for t in TASKS:
        p = TASKS_DIR / f"{t}.toml"
        if p.is_file():
            out[t] = tomllib.loads(p.read_text()).get("paper", {})
    return out


def _fmt(x: Any, nd: int = 2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def write_tables(out: Path, runs: list[dict[str, Any]]) -> Path:
    paper = _paper_numbers()
    with open(out / "results.csv", "w", newline="") as fh:
        cols = ["task", "strategy", "seed", "phi", "feasible", "budget_cpu_s", "cpu_used_s",
                "overshoot_s", "n_evaluations", "stop_reason", "paper_phi"]
        w = csv.DictWriter(fh, cols, extrasaction="ignore")
        w.writeheader()
        for r in runs:
            w.writerow({**r, "paper_phi": paper.get(r["task"], {}).get(r["strategy"])})
    with open(out / "evaluations.csv", "w", newline="") as fh:
        rows = [row for r in runs for row in r["trace"]]
        if rows:
            w = csv.DictWriter(fh, list(rows[0].keys()))
            w.writeheader()
            w.writerows(rows)
    by = {(r["task"], r["strategy"]): r for r in runs}
    strategies = [s for s in PAPER_ORDER if any(k[1] == s for k in by)]
    strategies += sorted({k[1] for k in by} - set(strategies))
    lines = ["# Results: mean terminal cost Phi over the 4 initial states (lower is better)", ""]
    lines += ["| Method | Perching (ours) | Perching (paper) | Landing (ours) | Landing (paper) |",
              "| --- | ---: | ---: | ---: | ---: |"]
    for s in strategies:
        cells = []
        for t in TASKS:
            r = by.get((t, s))
            cells += [_fmt(r["phi"]) if r else "not run", _fmt(paper.get(t, {}).get(s))]
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    lines += ["", "Every number in 'ours' is the runner's own cold evaluation of the strategy's best",
              "feasible design (the same deterministic evaluation for every strategy).", ""]
    lines += ["## Runs", "", "| task | strategy | seed | Phi | feasible | per-state costs | statuses | "
              "budget CPU s | used CPU s | evaluations | stop |", "| --- | --- | ---: | ---: | --- | --- | --- | ---: | ---: | ---: | --- |"]
    for r in runs:
        fr = r.get("final_record") or {}
        costs = ", ".join(_fmt(c) for c in fr.get("costs", []))
        st = ", ".join(sorted(set(fr.get("statuses", [])))) or "n/a"
        lines.append(f"| {r['task']} | {r['strategy']} | {r['seed']} | {_fmt(r['phi'])} | {r['feasible']} | "
                     f"{costs} | {st} | {r['budget_cpu_s']:g} | {r['cpu_used_s']:.1f} | {r['n_evaluations']} | {r['stop_reason']} |")
    lines += ["", "## Constraints of the final designs", "",
              "| task | strategy | mean confidence (>= 0.6) | mean L/D (>= 2.5) | min thickness margin (>= 0) | TE thickness |",
              "| --- | --- | ---: | ---: | ---: | ---: |"]
    for r in runs:
        c = (r.get("final_record") or {}).get("constraints", {})
        lines.append(f"| {r['task']} | {r['strategy']} | {_fmt(c.get('confidence_mean'), 3)} | "
                     f"{_fmt(c.get('lift_to_drag_mean'), 3)} | {_fmt(c.get('thickness_margin_min'), 4)} | "
                     f"{_fmt(c.get('te_thickness'), 5)} |")
    if runs:
        m = runs[0].get("machine", {})
        lines += ["", "## Provenance", "",
                  f"- machine: {m.get('processor')} ({m.get('machine')}), {m.get('cpus')} CPUs, "
                  f"{m.get('memory_gb')} GiB; python {m.get('python')}, casadi {m.get('casadi')}, jax {m.get('jax')}",
                  f"- codesign {m.get('codesign')}, produced {m.get('date')}",
                  f"- budgets (CPU s per run): {sorted({r['budget_cpu_s'] for r in runs})}",
                  "- figures: " + ", ".join(sorted(p.name for p in out.glob("*.png")))]
    notes = out / "NOTES.md"
    if notes.is_file():
        lines += ["", f"See [{notes.name}]({notes.name}) for how our numbers relate to the paper's."]
    path = out / "results.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def plot_convergence(out: Path, runs: list[dict[str, Any]]) -> list[Path]:
    """Best-so-far Phi against CPU time, one figure per task."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    for t in TASKS:
        rs = [r for r in runs if r["task"] == t and r["trace"]]
        if not rs:
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        for r in rs:
            pts = [(float(row["cpu_s"]), float(row["best_phi"])) for row in r["trace"] if row["best_phi"]]
            if not pts:
                continue
            x, y = zip(*pts)
            ax.step(x, y, where="post", marker="o" if len(x) < 3 else None, label=f"{r['strategy']} (seed {r['seed']})")
        ax.set_xlabel("CPU time (s)")
        ax.set_ylabel("best feasible Phi so far")
        ax.set_title(f"{t}: cost vs CPU time")
        ax.grid(alpha=0.3)
        ax.legend()
        p = out / f"convergence_{t}.png"
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def plot_trajectories(out: Path, runs: list[dict[str, Any]]) -> list[Path]:
    """x-z paths and speeds of the 4 initial states for each run's final design."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    for t in TASKS:
        rs = [r for r in runs if r["task"] == t and (r.get("final_record") or {}).get("trajectories")]
        if not rs:
            continue
        fig, axes = plt.subplots(2, len(rs), figsize=(5.5 * len(rs), 6), squeeze=False)
        for j, r in enumerate(rs):
            for i, tr in enumerate(r["final_record"]["trajectories"]):
                if tr is None:
                    continue
                X = np.asarray(tr["X"])
                axes[0, j].plot(X[:, 0], X[:, 1], label=f"state {i + 1}")
                axes[1, j].plot(tr["t"], np.hypot(X[:, 4], X[:, 5]), label=f"state {i + 1}")
            axes[0, j].plot([0], [0], "rx", ms=10)
            axes[0, j].set_title(f"{t}: {r['strategy']} (Phi = {_fmt(r['phi'])})")
            axes[0, j].set_xlabel("x (m)")
            axes[0, j].set_ylabel("z (m)")
            axes[0, j].set_aspect("equal", adjustable="datalim")
            axes[1, j].set_xlabel("t (s)")
            axes[1, j].set_ylabel("speed (m/s)")
            for a in axes[:, j]:
                a.grid(alpha=0.3)
                a.legend(fontsize=8)
        fig.tight_layout()
        p = out / f"trajectories_{t}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def plot_airfoils(out: Path, runs: list[dict[str, Any]]) -> list[Path]:
    """Final airfoil of every run beside NACA 4412."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    for t in TASKS:
        rs = [r for r in runs if r["task"] == t and r.get("final_record")]
        if not rs:
            continue
        fig, ax = plt.subplots(figsize=(7, 2.6))
        c = geometry.coordinates(geometry.NACA4412)
        ax.plot(c[:, 0], c[:, 1], "k--", lw=1, label="NACA 4412")
        for r in rs:
            c = geometry.coordinates(r["final_record"]["design"])
            ax.plot(c[:, 0], c[:, 1], label=r["strategy"])
        ax.set_aspect("equal")
        ax.set_title(f"{t}: final airfoils")
        ax.legend(fontsize=8)
        fig.tight_layout()
        p = out / f"airfoils_{t}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def make_report(out: str | Path) -> Path:
    """Redraw the table and every figure from the saved data in `out`."""
    out = Path(out)
    runs = load_runs(out)
    if not runs:
        raise FileNotFoundError(f"no runs under {out / 'runs'}: run `codesign bench` first")
    plot_convergence(out, runs)
    plot_trajectories(out, runs)
    plot_airfoils(out, runs)
    return write_tables(out, runs)

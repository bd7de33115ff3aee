"""The bench's figures, from saved run data alone (`rundata.load_runs`): PNGs per task,
written by ``codesign report --out <out>`` (results.md lists them under Provenance).

``convergence_<task>`` (best-so-far feasible Phi vs CPU s, every seed), ``anytime_<task>``
(median best-so-far over seeds with a min-max band, and the targets below Fixed's Phi),
``believed_<task>`` (per strategy and seed, the Phi the search believed beside the ranked Phi of the
same design, issue #40), ``airfoil_evolution_<task>``, ``trajectories_<task>`` (Fixed vs the best strategy's design,
4 initial states, dots at the collocation nodes), ``airfoils_<task>``. Where a figure shows
one design per strategy, it is the strategy's median-Phi seed (`rundata.representative`).
Times are CPU seconds; lengths in metres (trajectories) or chords (airfoils).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .. import geometry
from .rundata import (anytime_curves, final_phi, fixed_targets, fmt, improvements, ranked_phi, representative,
                      shown_record,
                      run_label, runs_frame, strategies_in, task_file, tasks_in, to_float)

COLORS = {"fixed": "tab:green", "sequential": "tab:purple", "evolutionary": "tab:orange",
          "cmaes": "tab:blue", "ngopt": "tab:cyan", "nested": "tab:red", "nested-sqp": "tab:brown"}
FIGURES = ("believed_", "convergence_", "anytime_", "airfoil_evolution_", "trajectories_", "airfoils_")
#: how `plot_trajectories` marks the collocation nodes on a path or a speed curve
NODE_MARKER = {"marker": ".", "ms": 3.5}


def _color(strategy: str) -> str:
    """The strategy's colour; a plug-in without one gets a fixed one of the colours left."""
    return COLORS.get(strategy, ("tab:pink", "tab:gray", "tab:olive")[sum(map(ord, strategy)) % 3])



def _coords(design: Any) -> np.ndarray | None:
    try:
        return geometry.coordinates(design)
    except (ValueError, TypeError):
        return None



def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt



def _save(fig: Any, path: Path, label: str | None = None) -> Path:
    """Write the figure; `label` (the quick bench's "not the benchmark" line) goes above it in red."""
    if label:
        fig.text(0.5, 1.0, label, ha="center", va="bottom", color="tab:red", fontsize=10, weight="bold", wrap=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return path



def _draw_convergence(ax: Any, r: dict[str, Any], runs: list[dict[str, Any]]) -> tuple[list[float], float]:
    """One run's best-so-far step curve (dashed if incomplete) and its pooled-score diamond;
    returns (the Phi values drawn, the run's last CPU s)."""
    pts = [(float(row["cpu_s"]), to_float(row["best_phi"])) for row in r["trace"]]
    pts = [p for p in pts if p[1] is not None]
    end = to_float(r.get("cpu_used_s")) or (pts[-1][0] if pts else 0.0)
    final, c, ys = final_phi(r), _color(r["strategy"]), []
    if pts:
        x, y = map(list, zip(*pts))
        if end > x[-1]:
            x, y = x + [end], y + [y[-1]]
        ax.step(x, y, where="post", color=c, lw=1.6, ls="--" if r["status"] == "incomplete" else "-",
                label=run_label(r, runs))
        ax.plot(x[0], y[0], "o", color=c, ms=4)
        ys += y
    if final is not None:
        ax.plot(end, final, "D", color=c, mec="k", ms=7, zorder=5, label=None if pts else run_label(r, runs))
        ys.append(final)
    return ys, end if ys else 0.0


def _log_scale_if_spread(ax: Any, ys: list[float]) -> None:
    """Log y scale with plain-number ticks when one value is far above the rest (max/min > 2.5)."""
    from matplotlib.ticker import NullFormatter
    lo, hi = min(ys), max(ys)
    if lo > 0 and hi / lo > 2.5:
        ax.set_yscale("log")
        nice = [m * 10.0**k for k in range(int(np.floor(np.log10(lo))), int(np.ceil(np.log10(hi))) + 1)
                for m in (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8)]
        ax.set_yticks([v for v in nice if lo / 1.1 <= v <= hi * 1.1])
        ax.yaxis.set_major_formatter("{x:g}")
        ax.yaxis.set_minor_formatter(NullFormatter())


def _draw_budgets(ax: Any, rs: list[dict[str, Any]], xmax: float) -> None:
    """A dotted vertical line at every budget of `rs` within the drawn CPU range."""
    for b in sorted({to_float(r.get("budget_cpu_s")) for r in rs} - {None}):
        if b <= 1.05 * xmax:
            ax.axvline(b, color="0.5", ls=":", lw=1)
            ax.annotate(f"budget {b:g} s", (b, 1), xycoords=("data", "axes fraction"), rotation=90,
                        va="top", ha="right", fontsize=7, color="0.4")


def plot_convergence(out: Path, runs: list[dict[str, Any]], label: str | None = None) -> list[Path]:
    """Best-so-far feasible Phi against CPU s, one figure per task, every seed; a diamond at
    (used CPU s, final Phi) marks the pooled score; incomplete runs dashed."""
    plt = _pyplot()
    from matplotlib.lines import Line2D
    paths = []
    for t in tasks_in(runs):
        rs = [r for r in runs if r["task"] == t]
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        drawn = [_draw_convergence(ax, r, runs) for r in rs]
        ys = [y for v, _ in drawn for y in v]
        if not ys:
            plt.close(fig)
            continue
        _draw_budgets(ax, rs, max(end for _, end in drawn))
        _log_scale_if_spread(ax, ys)
        ax.set_xlim(left=0)
        ax.set_xlabel("CPU time (s)")
        ax.set_ylabel("best feasible Phi so far (the search's own: task surrogate)"
                      + (" (log scale)" if ax.get_yscale() == "log" else ""))
        ax.set_title(f"{t}: the search's own best feasible Phi vs CPU time (every seed; not the ranked Phi)")
        ax.grid(alpha=0.3, which="both")
        handles, labels = ax.get_legend_handles_labels()
        handles.append(Line2D([], [], ls="", marker="D", color="0.7", mec="k", ms=7))
        labels.append("pooled score of the final design (score.json), at used CPU s")
        ax.legend(handles, labels, fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
        paths.append(_save(fig, out / f"convergence_{t}.png", label))
    return paths



def representative_label(r: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    """A legend label for a strategy's representative run: "nested", or "cmaes seed 1 (median-Phi
    seed of 3)" when the strategy has several seeds on the task."""
    n = sum(q["task"] == r["task"] and q["strategy"] == r["strategy"] and final_phi(q) is not None for q in runs)
    base = run_label(r, runs)
    return base + (f" (median-Phi seed of {n})" if n > 1 and final_phi(r) is not None else "")


def _draw_anytime(ax: Any, curves: Any, strategy: str) -> list[float]:
    """One strategy's median best-so-far step curve and its min-max band; returns the finite values drawn."""
    c = curves[curves["strategy"] == strategy]
    x = c["cpu_s"].to_numpy()
    med, lo, hi = (np.where(np.isinf(c[k].to_numpy()), np.nan, c[k].to_numpy()) for k in ("median", "min", "max"))
    n = int(c["n"].max()) if len(c) else 0
    ax.fill_between(x, lo, hi, step="post", color=_color(strategy), alpha=0.18, lw=0)
    ax.plot(x, med, drawstyle="steps-post", color=_color(strategy), lw=1.8,
            label=f"{strategy} ({n} seed{'s' if n != 1 else ''})")
    return [v for v in np.concatenate([lo, hi]) if np.isfinite(v)]


def _draw_targets(ax: Any, targets: dict[float, float]) -> None:
    """Dashed horizontal lines at the targets below Fixed's pooled Phi."""
    for lv, y in targets.items():
        ax.axhline(y, color="0.35", ls="--", lw=0.9)
        ax.annotate(f"-{100 * lv:g} % of Fixed ({y:.2f})", (1, y), xycoords=("axes fraction", "data"),
                    ha="right", va="bottom", fontsize=7, color="0.3")


def plot_anytime(out: Path, runs: list[dict[str, Any]], label: str | None = None) -> list[Path]:
    """Per task: each strategy's best-so-far feasible Phi (the search's own, trace.csv) against
    CPU s, median over its complete seeds with a min-max band, and dashed lines at the
    `rundata.TARGET_LEVELS` below Fixed's pooled Phi."""
    plt = _pyplot()
    targets = fixed_targets(runs_frame(runs))
    paths = []
    for t in tasks_in(runs):
        curves = anytime_curves(runs, t)
        if curves.empty:
            continue
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        ys = [v for s in strategies_in(runs) if (curves["strategy"] == s).any() for v in _draw_anytime(ax, curves, s)]
        if not ys:
            plt.close(fig)
            continue
        _draw_targets(ax, targets.get(t, {}))
        ax.set_xlim(left=0)
        ax.set_xlabel("CPU time (s)")
        ax.set_ylabel("best feasible Phi so far (the search's own: task surrogate)")
        ax.set_title(f"{t}: the search's own best so far, median over seeds (line) and min–max (band); "
                     "not the ranked Phi", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
        paths.append(_save(fig, out / f"anytime_{t}.png", label))
    return paths



def plot_believed(out: Path, runs: list[dict[str, Any]], label: str | None = None) -> list[Path]:
    """Per task, one axis: for every strategy and seed, the Phi the search believed (its own best
    so far at the end, `search_best_phi`: the task surrogate and its own trajectories; hollow) beside
    the ranked Phi of the same final design (`ranked_phi`: the rule's pooled score under NeuralFoil;
    filled), joined by a line. A seed without a ranked Phi (a state without a verified winner) is
    drawn believed only, with an x at the top of its line."""
    plt = _pyplot()
    paths = []
    for t in tasks_in(runs):
        rs_t = [r for r in runs if r["task"] == t]
        names = strategies_in(rs_t)
        fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(names) + 2.5), 4.5))
        drawn = False
        for i, s in enumerate(names):
            rs = sorted((r for r in rs_t if r["strategy"] == s), key=lambda r: r["seed"])
            for j, r in enumerate(rs):
                x = i + (j - (len(rs) - 1) / 2) * 0.18
                believed, scored = to_float(r.get("search_best_phi")), ranked_phi(r)
                if believed is None and scored is None:
                    continue
                drawn = True
                c = _color(s)
                if believed is not None and scored is not None:
                    ax.plot([x, x], [believed, scored], color=c, lw=1.2, alpha=0.7)
                if believed is not None:
                    ax.plot(x, believed, "o", mfc="white", mec=c, mew=1.5, ms=7)
                if scored is not None:
                    ax.plot(x, scored, "o", color=c, ms=7)
                elif believed is not None:
                    ax.plot(x, believed, "x", color="0.3", ms=9)
        if not drawn:
            plt.close(fig)
            continue
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
        ax.set_ylabel("Phi (mean terminal cost over the initial states)")
        ax.set_title(f"{t}: the Phi each search believed (hollow: its task surrogate, its own trajectories) "
                     "and the ranked Phi of the same design (filled: the rule's pooled score under NeuralFoil; "
                     "x: not ranked)", fontsize=9, wrap=True)
        ax.grid(alpha=0.3, axis="y")
        paths.append(_save(fig, out / f"believed_{t}.png", label))
    return paths


def _evolution_panel(r: dict[str, Any], max_intermediate: int) -> tuple[dict[str, Any], list, Any, int]:
    """(run, up to `max_intermediate` earlier best-so-far (CPU s, Phi, design), final design's
    coordinates or None, how many earlier best designs there were) of one panel."""
    imp = improvements(r["trace"])
    fr = r.get("final_record") or {}
    final = fr.get("design") if fr.get("design") is not None else (imp[-1][2] if imp else None)
    # earlier best-so-far designs: not the final one, not the start (drawn dashed anyway)
    imp = [i for i in imp if not np.allclose(i[2], geometry.NACA4412, atol=1e-8)
           and (final is None or not np.allclose(i[2], final, atol=1e-8))]
    keep = np.unique(np.linspace(0, len(imp) - 1, min(len(imp), max_intermediate)).round().astype(int))
    return r, [imp[i] for i in keep] if imp else [], _coords(final) if final is not None else None, len(imp)


def plot_airfoil_evolution(out: Path, runs: list[dict[str, Any]], max_intermediate: int = 6,
                           label: str | None = None) -> list[Path]:
    """Per task, one panel per strategy: NACA 4412 (dashed black), up to `max_intermediate`
    earlier best-so-far feasible designs coloured by the CPU s at which they were found, and
    the final design (bold black). Coordinates in chords."""
    plt = _pyplot()
    import matplotlib as mpl
    from matplotlib.lines import Line2D
    paths = []
    naca = geometry.coordinates(geometry.NACA4412)
    for t in tasks_in(runs):
        reps = [representative([r for r in runs if r["task"] == t and r["strategy"] == s])
                for s in strategies_in(runs)]
        panels = [_evolution_panel(r, max_intermediate) for r in reps if r is not None]
        if not panels:
            continue
        tmax = max([to_float(p[0].get("cpu_used_s")) or 0.0 for p in panels] + [1.0])
        norm, cmap = mpl.colors.Normalize(0, tmax), mpl.colormaps["viridis"]
        ys = np.concatenate([naca[:, 1]] + [p[2][:, 1] for p in panels if p[2] is not None])
        lo, hi = ys.min() - 0.02, ys.max() + 0.02
        ncols = 1 if len(panels) == 1 else 2
        nrows = -(-len(panels) // ncols)
        fig = plt.figure(figsize=(6.0 * ncols + 1.2, nrows * (5.6 * (hi - lo) / 1.08 + 0.45) + 0.8),
                         layout="constrained")
        axes = np.atleast_2d(fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True))
        for ax, (r, inter, final, n_imp) in zip(axes.flat, panels):
            ax.plot(naca[:, 0], naca[:, 1], "k--", lw=1)
            for cpu, _, d in inter:
                c = _coords(d)
                if c is not None:
                    ax.plot(c[:, 0], c[:, 1], color=cmap(norm(cpu)), lw=1)
            if final is not None:
                ax.plot(final[:, 0], final[:, 1], "k-", lw=2.2)
            what = ("no feasible design" if final is None else
                    f"final Phi {fmt(r.get('phi'))} (pooled, task surrogate)" if r["status"] == "complete" else "best so far")
            ax.set_title(f"{representative_label(r, runs)}: {what}; {n_imp} earlier best designs"
                         + (f", {len(inter)} shown" if n_imp > len(inter) else ""), fontsize=9)
            ax.set_aspect("equal")
            ax.set_xlim(-0.03, 1.05)
            ax.set_ylim(lo, hi)
            ax.grid(alpha=0.3)
        for ax in axes.flat[len(panels):]:
            ax.set_visible(False)
        for ax in axes[-1]:
            ax.set_xlabel("x / c")
        for ax in axes[:, 0]:
            ax.set_ylabel("y / c")
        fig.suptitle(f"{t}: how each strategy's best feasible airfoil changed over the run "
                     "(several seeds: the median-Phi seed)")
        fig.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, shrink=0.9, aspect=30,
                     label="CPU time when found (s)")
        fig.legend(handles=[Line2D([], [], color="k", ls="--", lw=1, label="NACA 4412 (start)"),
                            Line2D([], [], color="k", lw=2.2, label="final design"),
                            Line2D([], [], color=cmap(0.5), lw=1, label="earlier best-so-far (colour: CPU s)")],
                   loc="outside lower center", ncols=3, fontsize=8, frameon=False)
        paths.append(_save(fig, out / f"airfoil_evolution_{t}.png", label))
    return paths



def _best_representative(have: list[dict[str, Any]]) -> dict[str, Any]:
    """The median-Phi seed of the strategy whose median-Phi seed is lowest."""
    reps = [representative([r for r in have if r["strategy"] == s]) for s in strategies_in(have)]
    return min((r for r in reps if r is not None), key=ranked_phi)


def plot_trajectories(out: Path, runs: list[dict[str, Any]], label: str | None = None) -> list[Path]:
    """Per task: x-z paths (m) and speed (m/s) vs time (s) of the 4 initial states for the
    Fixed design (dashed) and the final design (solid) of the strategy with the lowest median
    Phi (its median-Phi seed), on the same axes. A small
    dot marks every collocation node (one row of the saved trajectory's "X"), so that one can
    see whether a manoeuvre is resolved by the mesh; a ring marks the final state."""
    plt = _pyplot()
    from matplotlib.lines import Line2D
    paths = []
    for t in tasks_in(runs):
        have = [r for r in runs if r["task"] == t and ranked_phi(r) is not None
                and (shown_record(r)[0] or {}).get("trajectories")]
        if not have:
            continue
        best = _best_representative(have)
        fixed = representative([r for r in have if r["strategy"] == "fixed"])
        shown = [(fixed, "--", "Fixed (NACA 4412)")] if fixed is not None and fixed is not best else []
        shown.append((best, "-", f"best: {representative_label(best, runs)}"))
        ocp = task_file(t).get("ocp", {})
        target = (ocp.get("x_target") or [0.0, 0.0])[:2]
        fig, (axp, axv) = plt.subplots(1, 2, figsize=(13, 4.6), gridspec_kw={"width_ratios": [1.6, 1]})
        n_states, n_nodes = 0, set()
        for r, ls, _ in shown:
            for i, tr in enumerate(shown_record(r)[0]["trajectories"]):
                if not tr:
                    continue
                X = np.asarray(tr["X"], dtype=float)
                if X.ndim != 2 or X.shape[1] < 6:
                    continue
                n_states = max(n_states, i + 1)
                n_nodes.add(len(X))
                axp.plot(X[:, 0], X[:, 1], ls, color=f"C{i}", lw=1.2, **NODE_MARKER)
                axp.plot(X[-1, 0], X[-1, 1], "o", color=f"C{i}", mfc="none", mew=1.5, ms=7)
                t_nodes = np.asarray(tr.get("t") or [], dtype=float)
                if t_nodes.shape == (len(X),):
                    axv.plot(t_nodes, np.hypot(X[:, 4], X[:, 5]), ls, color=f"C{i}", lw=1.2, **NODE_MARKER)
        if ocp.get("ground"):
            axp.axhline(0, color="saddlebrown", lw=2)
            axp.axhspan(axp.get_ylim()[0], 0, color="saddlebrown", alpha=0.12)
        axp.plot(*target, "kx", ms=11, mew=2.5, zorder=5)
        handles = [Line2D([], [], color=f"C{i}", label=f"state {i + 1}") for i in range(n_states)]
        handles += [Line2D([], [], color="k", ls=ls, label=f"{name}, Phi {fmt(ranked_phi(r))} "
                           f"(under {shown_record(r)[1]})") for r, ls, name in shown]
        nodes = "/".join(str(n) for n in sorted(n_nodes))
        handles.append(Line2D([], [], ls="", color="k", **NODE_MARKER, label=f"collocation nodes ({nodes} per path)"))
        handles.append(Line2D([], [], ls="", marker="o", color="k", mfc="none", mew=1.5, ms=7, label="final state"))
        handles.append(Line2D([], [], ls="", marker="x", color="k", mew=2.5,
                              label="target: start x, on the ground z = 0" if ocp.get("ground")
                              else "target (perch)"))
        axp.legend(handles=handles, fontsize=8, loc="best")
        axp.set_xlabel("x (m)")
        axp.set_ylabel("z (m)")
        axp.set_title(f"{t}: paths of the {n_states} initial states (dots: the {nodes} collocation nodes)")
        axv.set_xlabel("t (s)")
        axv.set_ylabel("speed |(xdot, zdot)| (m/s)")
        axv.set_title("speed (dots: collocation nodes)")
        for a in (axp, axv):
            a.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(_save(fig, out / f"trajectories_{t}.png", label))
    return paths



def plot_airfoils(out: Path, runs: list[dict[str, Any]], label: str | None = None) -> list[Path]:
    """Final airfoil (chords) of every strategy with a final design (its median-Phi seed when
    it has several), beside NACA 4412."""
    plt = _pyplot()
    paths = []
    for t in tasks_in(runs):
        have = [r for r in runs if r["task"] == t and (r.get("final_record") or {}).get("design") is not None]
        rs = [r for s in strategies_in(have) if (r := representative([q for q in have if q["strategy"] == s]))]
        if not rs:
            continue
        fig, ax = plt.subplots(figsize=(8, 2.8))
        c = geometry.coordinates(geometry.NACA4412)
        ax.plot(c[:, 0], c[:, 1], "k--", lw=1, label="NACA 4412")
        for r in rs:
            c = _coords(r["final_record"]["design"])
            if c is not None:
                ax.plot(c[:, 0], c[:, 1], color=_color(r["strategy"]), lw=1.4,
                        label=f"{representative_label(r, runs)} (pooled Phi, task surrogate: {fmt(r.get('phi'))})")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x / c")
        ax.set_ylabel("y / c")
        ax.set_title(f"{t}: final airfoils")
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
        paths.append(_save(fig, out / f"airfoils_{t}.png", label))
    return paths

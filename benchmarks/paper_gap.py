"""Which modelling choice separates our Fixed costs from the paper's (19.06 / 182.94)?

Evaluates NACA 4412 on each task under a few variants and prints, per variant, the mean
terminal cost Phi (what the paper's table reports) and the mean full OCP objective
(stage + terminal, what the paper's code prints). Writes reports/paper_gap.md.

    .venv/bin/python benchmarks/paper_gap.py [--out reports]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from codesign import geometry
from codesign.evaluator import Evaluator
from codesign.task import Task, load_task

# The paper code's 2D glider: m = 0.1 kg, 40 % fuselage, 60 % split by area (cvlab-epfl/AEROCOD).
PAPER_CODE_MASSES = {"m_f": 0.04, "m_w": 0.06 * 0.158 / 0.175, "m_e": 0.06 * 0.017 / 0.175}

VARIANTS = {
    "perching": [("ours (task file)", {}), ("paper code's mass 0.1 kg", {"glider": PAPER_CODE_MASSES}),
                 ("paper code's moment sign (theta'' = (r x F - M) / I)", {"glider": {"moment_sign": -1.0}})],
    "landing": [("ours (task file)", {}), ("no touchdown constraint (z_N free)", {"touchdown": False}),
                ("paper code's mass 0.1 kg", {"glider": PAPER_CODE_MASSES}),
                ("paper code's initial speed 2.5 m/s", {"speed": 2.5}),
                ("paper code's moment sign (theta'' = (r x F - M) / I)", {"glider": {"moment_sign": -1.0}})],
}


#: The paper's public code run at the paper's settings, outside this repository (issue #9):
#: the measurement this report quotes, with its provenance. Not recomputed here.
PAPER_CODE_RUN = """## The paper's own code at the paper's settings (measured outside this repository)

cvlab-epfl/AEROCOD at commit cbe0783, run on this kind of machine in 2D at the paper's stated
settings (mass 0.065 kg, R = 0.001, the paper's 4 landing states and Q, its own cold initial
guess, 111 RK4 steps of one free dt):

| task | states 1-4 (terminal cost) | mean | paper's table (Fixed) | solver |
| --- | --- | ---: | ---: | --- |
| landing | 29.63 / 31.06 / 30.33 / 29.77 | **30.20** | 182.94 | all Solve_Succeeded |
| perching | 8.75 / 14.54 / 9.83 / 19.86 | **13.24** | 19.06 | two of four stopped at IPOPT's 1000-iteration cap |

Its landing is a nose-down dive to theta = -90 deg, a flare at alpha about 28 deg and a
touchdown about 2.4 m from the start at 4.6-5.8 m/s. None of the variants tried there (mass
0.1, v0 2.5, R 0.02, moment sign, dt fixed at 0.02, another dt guess) comes near 183: they
range from 3.4 to 55.6. Found on the way: in 2D mode that code's wing chord is 0.01 m (Re
about 4,100 at 6 m/s), and its stage cost is `R u^2 + 1e-4 |x - x_target|_Q^2` per step with
no h factor. **The paper's landing number (182.94) is not reproducible from its own public
code**; its landing is the same kind of manoeuvre as ours. We keep the paper's column in
results.md with a footnote pointing here and do not hunt the 182.94 further.
"""


def variant(base: Task, over: dict) -> Task:
    """The task with one modelling choice changed."""
    task = base
    if "glider" in over:
        task = replace(task, glider=replace(task.glider, **over.pop("glider")))
    if "speed" in over:
        v = over.pop("speed")
        states = [list(s) for s in task.ocp.initial_states]
        for s in states:
            s[4] = v
        over["initial_states"] = states
    return task.with_overrides(**over) if over else task


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="reports")
    a = ap.parse_args()
    rows = []
    for name, variants in VARIANTS.items():
        base = load_task(name)
        paper = base.paper.get("fixed")
        for label, over in variants:
            ev = Evaluator(variant(base, dict(over)))
            t0 = time.process_time()
            rec = ev.evaluate(geometry.NACA4412)
            cpu = time.process_time() - t0
            full = float(np.mean([s.objective for s in rec.states]))
            stage = full - rec.cost
            x_end = float(np.mean([abs(s.X[-1, 0]) for s in rec.solutions if s is not None and s.success]))
            rows.append((name, label, rec.cost, full, stage, x_end, paper, rec.ok, cpu))
            print(f"{name:9} {label:38} Phi {rec.cost:8.3f}  full objective {full:8.3f}  "
                  f"stage part {stage:8.3f}  mean |x_N| {x_end:5.2f} m  paper {paper}  ok {rec.ok}  ({cpu:.0f} CPU s)",
                  flush=True)
    lines = ["# Our Fixed (NACA 4412) costs against the paper's", "",
             "Produced by `.venv/bin/python benchmarks/paper_gap.py` on " + time.strftime("%Y-%m-%d") + ".", "",
             "| task | variant | Phi (mean terminal) | mean full objective | stage part | mean x_N (m) | paper Fixed | all converged |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        lines.append(f"| {r[0]} | {r[1]} | {r[2]:.2f} | {r[3]:.2f} | {r[4]:.2f} | {r[5]:.2f} | {r[6]} | {r[7]} |")
    lines += ["", PAPER_CODE_RUN]
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "paper_gap.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

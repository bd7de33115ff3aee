"""The run journal: an append-only JSON-lines file, one line per evaluation, that survives SIGKILL.

Each line is written with a single `os.write` on a file opened with O_APPEND, so a process
killed at any instant leaves either the whole line or a partial last line without its
newline; `read_lines` drops (and `repair` truncates) such a tail. Nothing else is ever
rewritten in place, so no line already written can be lost.

Records travel as JSON (`record_to_json` / `record_from_json`): everything a strategy may
read (cost, per-state results, g, feasibility, gradient and constraint Jacobian) round-trips
exactly (Python floats print as their shortest exact repr). Their OCP solutions, which later
requests may warm-start from, are arrays: `save_solutions` writes them to one `.npz` per
evaluation (atomically, before the journal line), `load_solutions` reads them back, so a
replayed record warm-starts exactly as the original did. The fit coefficients W are not kept.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..evaluator import EvaluationRecord, StateResult
from ..inner.ocp import HERMITE_SIMPSON, OCPSolution

_SOLUTION_ARRAYS = ("X", "U", "Xm", "Um", "h", "primal", "lam_g", "lam_x", "x0")
_SOLUTION_SCALARS = ("status", "success", "iterations", "cpu_s", "objective", "terminal_cost", "warm")
#: written for a transcription other than Hermite-Simpson; a file without them holds Hermite-Simpson
#: solutions (and reads byte for byte as before the keys existed)
_TRANSCRIPTION_KEYS = ("transcription", "tau")


def json_safe(x: Any) -> Any:
    """JSON-safe copy: numpy to Python, non-finite floats to None (strict JSON)."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _float(x: Any) -> float:
    return float("nan") if x is None else float(x)


def record_to_json(rec: EvaluationRecord) -> dict[str, Any]:
    """Every field of `rec` but its OCP solutions and fit coefficients, as strict-JSON data."""
    return json_safe({
        "task": rec.task, "fingerprint": rec.fingerprint, "design": rec.design, "cost": rec.cost,
        "states": [s.__dict__ for s in rec.states], "constraints": rec.constraints, "g": rec.g,
        "feasible": rec.feasible, "cpu_s": rec.cpu_s, "cpu_fit_s": rec.cpu_fit_s, "mode": rec.mode,
        "error": rec.error, "grad": rec.grad, "g_jac": rec.g_jac, "grad_states": rec.grad_states,
        "grad_errors": rec.grad_errors, "cpu_grad_s": rec.cpu_grad_s,
        **({"joint": rec.joint} if rec.joint is not None else {}),
    })


def record_from_json(d: dict[str, Any]) -> EvaluationRecord:
    """The inverse of `record_to_json` (solutions empty, W None)."""
    states = [StateResult(index=int(s["index"]), status=s["status"], converged=bool(s["converged"]),
                          cost=_float(s["cost"]), objective=_float(s["objective"]),
                          iterations=int(s["iterations"]), cpu_s=_float(s["cpu_s"]), path=s["path"],
                          duration=_float(s["duration"]),
                          cold_cost=None if "cold_cost" not in s or (s["cold_cost"] is None and d.get("mode") not in ("verify", "score"))
                          else _float(s["cold_cost"]))
              for s in d["states"]]
    return EvaluationRecord(
        task=d["task"], fingerprint=d["fingerprint"], design=[float(v) for v in d["design"]],
        cost=_float(d["cost"]), states=states,
        constraints={k: _float(v) for k, v in d["constraints"].items()},
        g=[_float(v) for v in d["g"]], feasible=bool(d["feasible"]), cpu_s=_float(d["cpu_s"]),
        cpu_fit_s=_float(d["cpu_fit_s"]), mode=d["mode"], error=d["error"],
        grad=None if d.get("grad") is None else np.asarray(d["grad"], dtype=float),
        g_jac=None if d.get("g_jac") is None else np.asarray(d["g_jac"], dtype=float),
        grad_states=list(d.get("grad_states", [])), grad_errors=list(d.get("grad_errors", [])),
        cpu_grad_s=_float(d.get("cpu_grad_s", 0.0)), joint=d.get("joint"),
    )


def append_line(path: Path, text: str) -> None:
    """Append `text` + newline to `path` with one write call (whole line or a partial tail)."""
    data = (text.rstrip("\n") + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        view = memoryview(data)
        while view:  # a regular file takes it in one go; loop only for the pathological case
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)


def append_json(path: Path, obj: Any) -> None:
    append_line(path, json.dumps(json_safe(obj), allow_nan=False, separators=(",", ":")))


def repair(path: Path) -> int:
    """Truncate a partial last line (no newline) left by a killed writer; return bytes removed."""
    if not path.is_file():
        return 0
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return 0
    keep = data.rfind(b"\n") + 1
    with open(path, "r+b") as fh:
        fh.truncate(keep)
    return len(data) - keep


def read_json_lines(path: Path) -> list[Any]:
    """Every complete line of a JSON-lines file, parsed; a partial last line is ignored.

    Raises ValueError naming the line for a complete line that is not JSON (a damaged file
    is an error, never silently skipped)."""
    if not path.is_file():
        return []
    out = []
    lines = path.read_bytes().split(b"\n")
    for k, line in enumerate(lines[:-1], 1):  # the last piece is "" or a partial line
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: line {k} is not valid JSON ({exc})") from exc
    return out


def write_atomic(path: Path, text: str) -> None:
    """Replace `path` by `text` atomically (write a sibling, then rename)."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def save_solutions(path: Path, solutions: list[OCPSolution | None]) -> None:
    """Write a record's OCP solutions (arrays and scalars, no pickles) to `path` (compressed
    .npz), atomically."""
    arrays: dict[str, Any] = {"n": np.asarray(len(solutions))}
    for i, sol in enumerate(solutions):
        if sol is None:
            continue
        for k in _SOLUTION_ARRAYS:
            arrays[f"{i}.{k}"] = np.asarray(getattr(sol, k))
        for k in _SOLUTION_SCALARS + (_TRANSCRIPTION_KEYS if sol.transcription != HERMITE_SIMPSON else ()):
            arrays[f"{i}.{k}"] = np.asarray(getattr(sol, k))
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def load_solutions(path: Path) -> list[OCPSolution | None]:
    """The solutions `save_solutions` wrote ([] if the file is missing)."""
    if not path.is_file():
        return []
    with np.load(path, allow_pickle=False) as z:
        out: list[OCPSolution | None] = []
        for i in range(int(z["n"])):
            if f"{i}.primal" not in z:
                out.append(None)
                continue
            kw = {k: z[f"{i}.{k}"].copy() for k in _SOLUTION_ARRAYS}
            kw.update({k: z[f"{i}.{k}"].item() for k in _SOLUTION_SCALARS})
            kw["status"] = str(kw["status"])
            if f"{i}.transcription" in z:
                kw.update(transcription=str(z[f"{i}.transcription"].item()), tau=z[f"{i}.tau"].copy())
            out.append(OCPSolution(**kw))
    return out

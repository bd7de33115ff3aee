"""The store of candidate solves: every solve the scoring rule makes, kept under the key of what
it depends on, so that a score is the rule applied to stored solves and only what is new is solved.

A candidate solve is a pure function of

* the task's **rule**: every section of the task as read that changes a solve (`rule_key`:
  the platform, the OCP and its mesh, the surrogate and its envelope, [verify], the [score]
  keys of the refinement and of the screening fit; not the selection-only keys
  `SELECTION_KEYS`, the initial states, the paper's numbers or the path);
* the **model** it is solved under ("task": the task surrogate, "screen": the screening fit,
  "reference": NeuralFoil);
* the **design** psi (its float64 bytes) and the initial state x0;
* the **start**: a kind of cold start, or the key of the stored solve that produced it (a
  derivation key, as a build system keys an output by its inputs' keys), or for a solution
  read from a file (a run's final solutions) the hash of its arrays (`solution_key`);
* the **mesh**: the task's mesh is in the rule; a refinement's meshes follow from its start
  and the rule, so the kind of solve ("resolve", "refined", "coarsened") stands for them.

`solve_key` hashes these. A solve's record (status, objective, terminal cost, iterations, CPU s,
and for an audit its `verify.StateAudit`) is one small JSON file, ``<root>/<task>/<kk>/<key>.json``;
a solution that wins (an audit's refined solution that resolved) also keeps its arrays,
``<key>.npz``. One file per key, never rewritten: adding a strategy adds files and changes none,
which git diffs and merges line by line (SQLite or Parquet would rewrite one binary file per
added row). The arrays of every solve would cost about 60 kB each (primal, both multipliers),
some 10^4 solves for the bench: they are kept only for the winners. Any other solution a later
solve needs as its start (rare: a new candidate that shifts which ones are audited) is solved
again from its recipe, the same call with the same inputs, and checked against its record
(`StoreMismatch` if the objective differs: the store is then not a function of its keys).

`SolveStore(None)` keeps nothing (every call solves): the scoring rule without a store.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..inner.ocp import OCPSolution
from . import journal

#: The directory of a bench's store, beside its runs (`<out>/store`).
STORE_DIR = "store"
#: [score] keys that choose among solves but change none: left out of `rule_key`.
SELECTION_KEYS = ("homotopy_steps", "verify_candidates", "reference_solves", "refined_candidates",
                  "band_objective_rtol")
#: The key a stored (or store-made) solution carries in its `extras`.
KEY = "store_key"
#: Relative difference of objectives above which a re-solved recipe disagrees with its record.
MISMATCH_RTOL = 1e-9

_SCALARS = ("status", "success", "iterations", "cpu_s", "objective", "terminal_cost")


class StoreMismatch(RuntimeError):
    """A solve repeated from its recipe does not reproduce its stored record."""


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def rule_key(task: Any) -> str:
    """What every solve of `task` depends on besides its own inputs (module docstring), 16 hex."""
    d = asdict(task)
    for k in ("path", "paper", "validation_states"):
        d.pop(k, None)
    d["ocp"].pop("initial_states", None)  # x0 is in each solve's key
    for k in SELECTION_KEYS:
        d["score"].pop(k, None)
    return _digest(d)[:16]


def array_key(*arrays: Any) -> str:
    """A hash of arrays' dtypes, shapes and bytes."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a))
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def solution_key(sol: OCPSolution) -> str:
    """The key a start is known by: the store's key of the solve that made it, or (a solution
    read from a file) "file:" and the hash of the arrays a warm start reads."""
    key = sol.extras.get(KEY) if isinstance(getattr(sol, "extras", None), dict) else None
    if key:
        return str(key)
    return "file:" + array_key(sol.primal, sol.lam_g, sol.lam_x, sol.h, sol.x0, sol.tau,
                               np.asarray(str(sol.transcription)))[:32]


def solve_key(kind: str, rule: str, model: str, design: Any, x0: Any, start: str = "") -> str:
    """The key of one solve: its kind ("cold", "warm", "resolve", "refined", "coarsened"), the
    rule's key, the model, the design (18,) and x0 (7,) by their float64 bytes, the start's key."""
    blob = [kind, rule, model, array_key(np.asarray(design, dtype=float)), array_key(np.asarray(x0, dtype=float)),
            start]
    return _digest(blob)[:32]


def summary(sol: OCPSolution) -> dict[str, Any]:
    """The record of one solve (JSON-ready; floats round-trip exactly)."""
    d: dict[str, Any] = {}
    for k in _SCALARS:
        v = getattr(sol, k)
        d[k] = None if isinstance(v, float) and not np.isfinite(v) else v
    d["success"], d["iterations"], d["status"] = bool(d["success"]), int(d["iterations"]), str(d["status"])
    d["cpu_s"] = float(d["cpu_s"])
    d["model"] = sol.extras.get("model") if isinstance(sol.extras, dict) else None
    return d


class StoredSolution:
    """A stored solve seen through its record: status, objective, terminal cost, iterations and
    CPU s are the record's; any array (X, primal, h, ...) loads the stored arrays or, without
    them, repeats the recipe (`solve`) once and checks it against the record."""

    def __init__(self, key: str, record: dict[str, Any], load: Callable[[], OCPSolution]):
        self._key, self._record, self._load, self._sol = key, record, load, None
        self.status = str(record["status"])
        self.success = bool(record["success"])
        self.iterations = int(record["iterations"])
        self.cpu_s = float(record["cpu_s"])
        self.objective = float("nan") if record["objective"] is None else float(record["objective"])
        self.terminal_cost = float("nan") if record["terminal_cost"] is None else float(record["terminal_cost"])
        self.extras = {KEY: key, **({"model": record["model"]} if record.get("model") else {})}

    def materialised(self) -> OCPSolution:
        """The solution with its arrays (loaded, or solved again from its recipe), its record's
        scalars and key."""
        if self._sol is None:
            sol = self._load()
            if self.success and not _same(sol.objective, self.objective):
                raise StoreMismatch(f"store key {self._key}: the recipe gives objective {sol.objective!r}, the "
                                    f"record {self.objective!r}; the solve is not a function of its key")
            sol.cpu_s = self.cpu_s
            sol.extras[KEY] = self._key
            self._sol = sol
        return self._sol

    def __getattr__(self, name: str) -> Any:  # only for what the record does not hold
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.materialised(), name)


def _same(a: float, b: float) -> bool:
    return a == b or abs(a - b) <= MISMATCH_RTOL * max(abs(a), abs(b))


class SolveStore:
    """The store under `root` (a directory; None: nothing kept). Counts what it served
    (`hits`), solved (`misses`) and re-solved for arrays it does not keep (`recomputed`).
    `read=False`: nothing is served, every solve is made and its record written over the
    stored one (`--fresh`)."""

    def __init__(self, root: str | Path | None, read: bool = True):
        self.root = None if root is None else Path(root)
        self.read = read
        self.hits = self.misses = self.recomputed = 0
        self.saved_cpu_s = 0.0

    def __repr__(self) -> str:
        return f"SolveStore({self.root})"

    def counts(self) -> dict[str, Any]:
        """Hits, misses, recomputed arrays, and the CPU s of the solves served (their records')."""
        return {"hits": self.hits, "misses": self.misses, "recomputed": self.recomputed,
                "saved_cpu_s": round(self.saved_cpu_s, 2)}

    def _path(self, task: str, key: str, suffix: str) -> Path:
        assert self.root is not None
        return self.root / task / key[:2] / f"{key}{suffix}"

    def get(self, task: str, key: str) -> dict[str, Any] | None:
        """The record stored under `key` (None if absent, without a root, or not `read`)."""
        if self.root is None or not self.read:
            return None
        p = self._path(task, key, ".json")
        try:
            return json.loads(p.read_text())
        except FileNotFoundError:
            return None
        except ValueError as exc:
            raise ValueError(f"{p}: not a valid store record ({exc}); delete it to solve it again") from exc

    def put(self, task: str, key: str, record: dict[str, Any], arrays: list[OCPSolution | None] | None = None) -> None:
        """Keep `record` (and, given, the solutions' arrays) under `key`, atomically."""
        if self.root is None:
            return
        p = self._path(task, key, ".json")
        p.parent.mkdir(parents=True, exist_ok=True)
        if arrays:
            journal.save_solutions(self._path(task, key, ".npz"), arrays)
        journal.write_atomic(p, json.dumps(journal.json_safe({"key": key, **record}), indent=1, sort_keys=True))

    def arrays(self, task: str, key: str) -> list[OCPSolution | None] | None:
        """The solutions' arrays kept under `key`, None if none were."""
        if self.root is None:
            return None
        p = self._path(task, key, ".npz")
        return journal.load_solutions(p) if p.is_file() else None

    def solve(self, task: str, key: str, fn: Callable[[], OCPSolution], keep: bool = False) -> OCPSolution:
        """The solve `fn` under `key`: from the store if recorded (a `StoredSolution`), else
        solved now and recorded (its arrays too with `keep`)."""
        rec = self.get(task, key)
        if rec is not None:
            self.hits += 1
            self.saved_cpu_s += float(rec["solution"]["cpu_s"])
            return StoredSolution(key, rec["solution"], lambda: self._load_or_solve(task, key, fn))
        self.misses += 1
        sol = fn()
        sol.extras[KEY] = key
        self.put(task, key, {"solution": summary(sol)}, [sol] if keep else None)
        return sol

    def solve_group(self, task: str, key: str, fn: Callable[[], list[tuple[str, OCPSolution]]]
                    ) -> list[tuple[str, OCPSolution]]:
        """Solves made together by one call (`Evaluator.cold_candidates`: glide and continuation),
        [(label, solution)], each known as ``<key>/<label>``; from the store if recorded."""
        rec = self.get(task, key)
        if rec is None:
            self.misses += 1
            out = fn()
            for label, sol in out:
                sol.extras[KEY] = f"{key}/{label}"
            self.put(task, key, {"solutions": [{"label": label, "solution": summary(sol)} for label, sol in out]})
            return out
        self.hits += 1
        self.saved_cpu_s += sum(float(r["solution"]["cpu_s"]) for r in rec["solutions"])
        again: dict[str, OCPSolution] = {}

        def load(label: str) -> OCPSolution:
            if not again:
                self.recomputed += 1
                again.update(fn())
            return again[label]
        return [(r["label"], StoredSolution(f"{key}/{r['label']}", r["solution"], lambda lab=r["label"]: load(lab)))
                for r in rec["solutions"]]

    def audit(self, task: str, key: str, fn: Callable[[], tuple[dict[str, Any], OCPSolution, bool]]
              ) -> tuple[dict[str, Any], OCPSolution]:
        """A refinement and audit under `key`: `fn()` -> (the audit, JSON-ready; the refined
        solution; whether to keep its arrays, i.e. it may win). Returns the audit as its JSON
        round trip (the same dict whether stored or made now) and the refined solution, known as
        ``<key>/refined``."""
        sub = f"{key}/refined"
        rec = self.get(task, key)
        if rec is not None:
            self.hits += 1
            self.saved_cpu_s += float(rec.get("cpu_s") or 0.0)
            return rec["audit"], StoredSolution(sub, rec["solution"],
                                                lambda: self._load_or_solve(task, key, lambda: fn()[1]))
        self.misses += 1
        t0 = time.process_time()
        audit, sol, keep = fn()
        sol.extras[KEY] = sub
        audit = json.loads(json.dumps(journal.json_safe(audit)))
        self.put(task, key, {"audit": audit, "solution": summary(sol), "cpu_s": round(time.process_time() - t0, 3)},
                 [sol] if keep else None)
        return audit, sol

    def _load_or_solve(self, task: str, key: str, fn: Callable[[], OCPSolution]) -> OCPSolution:
        kept = self.arrays(task, key)
        if kept and kept[0] is not None:
            return kept[0]
        self.recomputed += 1
        return fn()


#: Keys of a score.json (at any depth) that say when or how fast, not what: `content` leaves them out.
TIME_KEYS = ("scored", "store_counts", "wall_s")


def content(d: Any) -> Any:
    """`d` (JSON data) without its times: keys in `TIME_KEYS` or ending in "cpu_s". Two scores
    with the same content are the same score (incremental and from-scratch scoring agree so)."""
    if isinstance(d, dict):
        return {k: content(v) for k, v in d.items() if k not in TIME_KEYS and not k.endswith("cpu_s")}
    if isinstance(d, list):
        return [content(v) for v in d]
    return d


def arrays_of(sol: OCPSolution) -> OCPSolution:
    """`sol` with its arrays: a `StoredSolution` materialised, any other solution as it is."""
    return sol.materialised() if isinstance(sol, StoredSolution) else sol

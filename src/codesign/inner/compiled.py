"""CasADi functions compiled to C once and kept on disk, loaded with `casadi.external`.

A function and the derivatives IPOPT asks of it are generated into one C file
(`casadi.CodeGenerator`); the shared library is named by a hash of that source, the CasADi
version, the compiler and its flags, so the same function is compiled once per machine and
every later process (a bench worker, a CLI call, a test) loads it in milliseconds. Before this
cache each GliderOCP compiled its surrogate's four functions with CasADi's `jit` (about 7.5 CPU
s per Evaluator on the test suite's short task, two OCP builds) and left their .c/.o/.so files
behind in the temporary directory.

Side effects live here only: the cache directory and the compiler subprocess. Nothing here
knows about the glider or the task.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Sequence

import casadi as ca

#: Environment: the directory of compiled libraries (default: $XDG_CACHE_HOME/codesign-bench/compiled,
#: or ~/.cache/codesign-bench/compiled).
CACHE_ENV = "CODESIGN_CACHE_DIR"
FLAGS = ("-O2", "-fPIC", "-shared")


class CompileError(RuntimeError):
    """No usable compiled library (no compiler, a failed compilation, an unwritable cache)."""


def cache_dir() -> Path:
    """Where compiled libraries are kept (created on first use)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "codesign-bench" / "compiled"


def source(fn: ca.Function, derivatives: Sequence[ca.Function]) -> str:
    """The C source of `fn` and its `derivatives` (each keeps its CasADi name, e.g.
    "fwd1_<name>", which is how `casadi.external` finds a derivative in the library)."""
    cg = ca.CodeGenerator(f"{fn.name()}.c")
    for f in (fn, *derivatives):
        cg.add(f)
    return cg.dump()


def library(code: str, name: str, compiler: str) -> Path:
    """The shared library of C `code`, from the cache or compiled now with `compiler`.

    Concurrent processes may compile the same library at once: each writes its own temporary
    file in the cache directory and renames it into place (atomic), so a reader never sees a
    partial library."""
    key = hashlib.sha256("\0".join([code, ca.__version__, compiler, *FLAGS]).encode()).hexdigest()[:20]
    path = cache_dir() / f"{name}_{key}.so"
    if path.is_file():
        return path
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{name}-") as tmp:
            c_file, so_file = Path(tmp) / f"{name}.c", Path(tmp) / f"{name}.so"
            c_file.write_text(code)
            run = subprocess.run([compiler, *FLAGS, str(c_file), "-o", str(so_file)],
                                 capture_output=True, text=True)
            if run.returncode != 0:
                raise CompileError(f"{compiler} failed on {name}: {run.stderr[-2000:]}")
            os.replace(so_file, path)
    except OSError as exc:
        raise CompileError(f"cannot write the compiled library {path}: {exc}") from exc
    return path


def compiled(fn: ca.Function, derivatives: Sequence[ca.Function], options: dict | None = None,
             compiler: str | None = None) -> ca.Function:
    """`fn` as an external function from a cached compiled library holding it and its
    `derivatives`; `options` are the external function's (e.g. `is_diff_in`). Raises
    `CompileError` when there is no C compiler or the compilation fails."""
    compiler = compiler or shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        raise CompileError("no C compiler (gcc or cc) on PATH")
    path = library(source(fn, derivatives), fn.name(), compiler)
    try:
        return ca.external(fn.name(), str(path), options or {})
    except RuntimeError as exc:
        raise CompileError(f"cannot load {path}: {exc}") from exc

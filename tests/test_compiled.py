"""codesign.inner.compiled: a CasADi function and its derivatives compiled once, cached on disk."""

from __future__ import annotations

import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from codesign.inner import compiled

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                              reason="no C compiler")


def _example() -> tuple[ca.Function, list[ca.Function]]:
    z, w = ca.SX.sym("z", 2), ca.SX.sym("w", 3)
    out = ca.vertcat(ca.sin(z[0]) * w[0] + z[1] ** 2 * w[1], ca.exp(z[0] * z[1]) * w[2])
    f = ca.Function("example_point", [z, w], [out], {"is_diff_in": [True, False]})
    adj = f.reverse(1)
    return f, [f.forward(1), adj, adj.forward(1)]


@needs_cc
def test_compiled_values_and_second_derivatives_are_the_graphs(tmp_path, monkeypatch):
    monkeypatch.setenv(compiled.CACHE_ENV, str(tmp_path))
    f, ders = _example()
    ext = compiled.compiled(f, ders, {"is_diff_in": [True, False]})
    assert len(list(tmp_path.glob("*.so"))) == 1  # one library for the function and its derivatives
    zs, w = ca.SX.sym("zs", 2), np.array([0.3, -1.2, 0.7])
    outs = []
    for fn in (ext, f):  # the compiled call node against the SX graph, inside an expression
        e = ca.sumsqr(fn(zs, w)) + fn(zs, w)[1]
        H, g = ca.hessian(e, zs)
        outs.append(ca.Function("h", [zs], [e, g, H]))
    for z in ([0.4, -0.9], [1.3, 0.2]):
        for a, b in zip(outs[0](z), outs[1](z)):
            np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-13, atol=1e-13)


@needs_cc
def test_a_cached_library_is_loaded_without_compiling(tmp_path, monkeypatch):
    monkeypatch.setenv(compiled.CACHE_ENV, str(tmp_path))
    f, ders = _example()
    compiled.compiled(f, ders)
    first = sorted(tmp_path.iterdir())

    def no_compiler(*args, **kwargs):
        raise AssertionError(f"compiled again: {args}")

    monkeypatch.setattr(subprocess, "run", no_compiler)
    again = compiled.compiled(f, ders)
    assert float(again([0.4, -0.9], [1, 2, 3])[0]) == pytest.approx(float(f([0.4, -0.9], [1, 2, 3])[0]), rel=1e-15)
    assert sorted(tmp_path.iterdir()) == first  # one library, no temporary files left


def test_no_compiler_or_a_failing_one_is_a_compile_error(tmp_path, monkeypatch):
    monkeypatch.setenv(compiled.CACHE_ENV, str(tmp_path / "cache"))
    f, ders = _example()
    with pytest.raises(compiled.CompileError, match="failed on example_point"):
        compiled.compiled(f, ders, compiler=shutil.which("false") or "false")
    assert not list((tmp_path / "cache").glob("*.so")) and not list((tmp_path / "cache").glob(".*"))
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(compiled.CompileError, match="no C compiler"):
        compiled.compiled(f, ders)


def test_the_cache_directory_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv(compiled.CACHE_ENV, str(tmp_path / "x"))
    assert compiled.cache_dir() == tmp_path / "x"
    monkeypatch.delenv(compiled.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compiled.cache_dir() == tmp_path / "xdg" / "codesign-bench" / "compiled"


@pytest.mark.slow  # tens of CPU s: `make test-slow` (README, "Tests")
def test_the_persistent_jax_cache_changes_no_number(tmp_path):
    """NeuralFoil's maps compiled afresh, compiled into an empty on-disk cache and loaded from
    it give the same bits (the surrogate coefficients and constraints of a design)."""
    import os
    import sys

    code = ("import hashlib, numpy as np, codesign; from codesign import aerodynamics, geometry; "
            "from codesign.task import load_task; W, g, _ = aerodynamics.task_maps(geometry.NACA4412 + 1e-3, "
            "load_task('perching')); print(hashlib.sha256(np.asarray(W).tobytes() + np.asarray(g).tobytes()).hexdigest(), "
            "len(list((__import__('pathlib').Path(os.environ['CODESIGN_CACHE_DIR']) / 'jax').glob('*'))) if "
            "os.environ.get('CODESIGN_JAX_CACHE') != '0' else 0)")
    code = "import os; " + code
    env = {**os.environ, "CODESIGN_CACHE_DIR": str(tmp_path)}
    run = lambda **e: subprocess.run([sys.executable, "-c", code], env={**env, **e}, capture_output=True,  # noqa: E731
                                     text=True, check=True).stdout.split()
    fresh, first, again = run(CODESIGN_JAX_CACHE="0"), run(), run()
    assert fresh[0] == first[0] == again[0]
    assert int(first[1]) > 0 and int(again[1]) == int(first[1])  # written once, then read

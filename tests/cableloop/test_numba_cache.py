"""Compiled code is never stale: with the cache warm (numba's and the ahead-of-time module), a
change in a callee in another module (Eq. 11's actuator-mass term in mechanism/fast.py, called by
the control law's kernel in controller/law.py) changes the caller's result. Run on a temporary
copy of the package."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import coldbuild
from tests.support.coldbuild import copy_package

PROBE = """
import numpy as np, cableloop, os
from cableloop import _jit
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.fast import PointModel
from cableloop.controller.law import control_law
assert cableloop.__file__.startswith(os.environ["PKG"]), cableloop.__file__
m = PointModel(Mechanism.planar(0.3, 0.25, 0.5, 20.0))
z = np.zeros(2)
ref = (z + 0.01, z + 0.2, z + 1.0)
fm, fa, fb = control_law(m, z + 0.01, z + 0.1, np.zeros(2), 1e-3, ref, ref, 1.0, 0.0, 400.0, 40.0)
print(_jit.mode())
print(os.environ["NUMBA_CACHE_DIR"])
print(repr(fm.tolist()))
"""


def _env(tmp: Path, cache: Path) -> dict[str, str]:
    return coldbuild.env(tmp, cache, CABLELOOP_AOT="")  # the default unless given


def _probe(tmp: Path, cache: Path, **env: str) -> tuple[str, str, str]:
    r = subprocess.run([sys.executable, "-c", PROBE], cwd=tmp, env={**_env(tmp, cache), **env}, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    mode, cache_dir, fm = r.stdout.strip().splitlines()[-3:]
    return mode, cache_dir, fm


@pytest.mark.xdist_group("cold_build")
def test_a_changed_callee_is_recompiled_with_the_cache_warm(cold_build):
    """Warm, edit, run, restore, run: numba's own cache (keyed on the caller's file alone)
    recompiles the caller for the edit and then keeps that build after the restore — the old
    model runs on. Keyed on the whole source, the restore finds its first build again, numba's
    and the ahead-of-time module alike."""
    src, cache = cold_build.src, cold_build.cache
    assert cold_build.warm_json()["aot"]["built"]  # numba's cache and the module, from cold
    m1, d1, fm1 = _probe(src, cache)  # the ahead-of-time module
    j1 = _probe(src, cache, CABLELOOP_AOT="0")  # numba's cache
    assert any(Path(d1).rglob("*.nbi")), "the warm-up left no cached kernels"
    fast = cold_build.pkg / "mechanism" / "fast.py"
    text = fast.read_text()
    old = "fm[i] = fm[i] + mm[i] * (jp + kl[i])"  # Eq. 11's actuator-mass term
    assert text.count(old) == 1
    try:
        fast.write_text(text.replace(old, "fm[i] = fm[i] + 0.0 * mm[i] * (jp + kl[i])"))
        m3, d3, fm3 = _probe(src, cache)
    finally:
        fast.write_text(text)  # restored
    m4, d4, fm4 = _probe(src, cache)
    j4 = _probe(src, cache, CABLELOOP_AOT="0")
    assert j1[2] == fm1
    assert fm3 != fm1, (fm1, fm3)  # the callee's change is in the caller's result
    assert fm4 == fm1 and j4[2] == fm1, (fm1, fm4, j4)  # and after the restore the original model runs again
    assert d4 == d1 == j1[1] == j4[1] and d3 != d1  # one key per source: the warm cache is used
    assert (m1, j1[0], m3, m4, j4[0]) == ("aot", "jit", "jit", "aot", "jit")  # the edited source: no module


MOVED = """
from cableloop import _numba_cache
done = _numba_cache.announce_compiles(lambda m: None)
from cableloop.controller.trajectory import _step5_nb
print(_step5_nb(0.25)[0], len(done))
"""


def test_a_checkout_elsewhere_finds_the_kernels_compiled_for_the_same_source(tmp_path):
    """The cache's layout follows the package, not the checkout's path: a second copy of the same
    source (a CI runner's fresh workspace) loads what the first compiled; an edit still misses."""
    cache = tmp_path / "cache"

    def run(src: Path) -> tuple[str, int]:
        r = subprocess.run([sys.executable, "-c", MOVED], cwd=src, capture_output=True, text=True, timeout=600,
                           env={**_env(src, cache), "CABLELOOP_AOT": "0"})
        assert r.returncode == 0, r.stderr[-3000:]
        value, compiled = r.stdout.split()
        return value, int(compiled)

    first, second = tmp_path / "a" / "src", tmp_path / "b" / "deeper" / "src"
    copy_package(first)
    copy_package(second)
    assert run(first)[1] >= 1  # compiled (and cached)
    assert run(second)[1] == 0  # the same source at another path: loaded
    traj = second / "cableloop" / "controller" / "trajectory.py"
    traj.write_text(traj.read_text() + "\n# edited\n")
    assert run(second)[1] >= 1  # another source: another key, compiled

"""The ahead-of-time kernels (``cableloop._jit``, ``cableloop.app.aot_build``): a run on them computes
what numba's JIT computes, without importing numba; arguments their signatures do not declare
never reach them; they live under the source key, so a changed source never loads them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cableloop import _jit, _numba_cache
from tests.conftest import CONFIGS, ROOT

pytestmark = pytest.mark.xdist_group("aot")  # one build of the module for the whole suite

TIMING = {"compute_p99_us", "timing", "wall_s", "real_time_factor", "startup_s"}


def _run(code: str, env: dict[str, str] | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=900,
                          env={**os.environ, "CABLELOOP_AOT": "", **(env or {})})  # the default unless given


@pytest.fixture(scope="module")
def aot() -> Path:
    """The module of this checkout in the default cache (``make venv`` builds it; here if not)."""
    path = _jit.aot_path(_numba_cache.cache_dir())
    assert path is not None, "no CPU tag on this machine"
    if not path.is_file():
        r = subprocess.run([sys.executable, "-m", "cableloop", "warm", str(CONFIGS / "planar.toml"), "--json"],
                           cwd=ROOT, capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-3000:]
        assert json.loads(r.stdout)["aot"]["path"] == str(path), r.stdout
    return path


HIL = """
import sys
from cableloop import cli, _jit
rc = cli.main(["hil", "configs/planar.toml", "--periods", "2", "--ramp-periods", "1", "--json"])
print("MODE", _jit.mode(), "numba" in sys.modules, file=sys.stderr)
sys.exit(rc)
"""


def test_a_hil_run_on_the_aot_module_is_the_jit_run_without_numba(aot):
    runs = {}
    for flag in ("1", "0"):
        r = _run(HIL, {"CABLELOOP_AOT": flag})
        assert r.returncode == 0, r.stderr[-3000:]
        runs[flag] = (json.loads(r.stdout), r.stderr.strip().splitlines()[-1])
    (on, on_mode), (off, off_mode) = runs["1"], runs["0"]
    assert on_mode == "MODE aot False", on_mode  # every kernel the run called came from the module
    assert off_mode == "MODE jit True", off_mode
    assert on["completed"] and on["slack_events"] == 0
    same = {k: v for k, v in on.items() if k not in TIMING}
    assert same == {k: v for k, v in off.items() if k not in TIMING}  # bit for bit


GUARD = """
import numpy as np
from cableloop import _jit
from cableloop.controller import trajectory as T
from cableloop.hil_sim import plant as P
g = T._sinusoid2
assert type(g).__name__ == "Guard", type(g)
e, p0 = np.array([0.3, 0.4]), np.array([0.01, -0.02])
args = (0.1, 10.0, 1.0, 5.0, 0.3, 0.4)
ro = e.copy(); ro.flags.writeable = False
swapped = e.astype(e.dtype.newbyteorder())
bad = {"int64": np.array([3, 4]), "2-D": e.reshape(1, 2), "strided": np.array([0.3, 9.0, 0.4])[::2],
       "float32": e.astype(np.float32), "read-only": ro, "byte-swapped": swapped, "list": [0.3, 0.4]}
print("GOOD", g.check(e, p0, *args), g.check(e, p0, np.float64(0.1), *args[1:]))
print("BAD", sorted(k for k, v in bad.items() if g.check(v, p0, *args)))
print("SCALAR", g.check(e, p0, 1, *args[1:]), g.check(e, p0, True, *args[1:]), g.check(e, p0, *args[:-1]))
adv = P._advance
print("SPEC", adv.spec)
print("SOURCE", g.py_func.__qualname__, adv.py_func.__module__)
for spec in ("F0", "Q", "F"):
    try:
        type(g)(g, spec, g)
        print("ACCEPTED", spec)
    except ValueError:
        pass
ref = g(e, p0, *args)
assert _jit.mode() == "aot"
got = g(bad["strided"], p0, *args)  # the same values, strided: numba's JIT, not the module
print("SWITCH", _jit.mode(), type(T._sinusoid2).__name__, all(np.array_equal(a, b) for a, b in zip(ref, got)))
print("PENDING", T._step5_nb(0.25))
"""


def test_arguments_the_signature_does_not_declare_go_to_numbas_jit(aot):
    r = _run(GUARD)
    assert r.returncode == 0, r.stderr[-3000:]
    out = {line.split(" ", 1)[0]: line.split(" ", 1)[1] for line in r.stdout.splitlines()}
    assert out["GOOD"] == "True True"
    assert out["BAD"] == "[]"  # none of them would reach the compiled code
    assert out["SCALAR"] == "False False False"  # int or bool for a float; one argument short
    # _advance(y, steps, dt, n, d, A, B, ...): float64 1-D, int64, float, int64, int64, float64 2-D ...
    assert out["SPEC"].startswith("F1ifiiF2F2F1F1f"), out["SPEC"]
    assert "ACCEPTED" not in r.stdout
    assert out["SOURCE"] == "_sinusoid2 cableloop.hil_sim.plant"  # .py_func, as on numba's dispatchers
    assert out["SWITCH"] == "jit CPUDispatcher True"  # the process moved to the JIT, same numbers
    s = 0.25
    assert out["PENDING"] == str((s ** 3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2,
                                  60 * s * (1 - s) * (1 - 2 * s)))


MEMO = """
import pickle
calls = [0]
loads = pickle.loads
def counting(*a, **k):
    calls[0] += 1
    return loads(*a, **k)
pickle.loads = counting  # before the module loads: pycc's numba_unpickle keeps the function it finds
import numpy as np
from cableloop import _jit
from cableloop.controller import trajectory as T
args = (np.array([0.6, 0.8]), np.array([0.01, -0.02]), 0.1, 10.0, 1.0, 5.0, 0.3, 0.4)
first = T._sinusoid2(*args)
n0 = calls[0]
same = all(all(np.array_equal(a, b) for a, b in zip(T._sinusoid2(*args)[1], first[1])) for _ in range(500))
kinds = {type(a).__name__ for a in (*first[0], *first[1])}
print(_jit.mode(), n0 > 0, calls[0] - n0, same, sorted(kinds))
"""


def test_arrays_the_module_returns_do_not_unpickle_their_class_on_every_call(aot):
    """Each returned array's class is a pickled constant in the module: unpickled once (as
    numba's JIT does), not at each of the 500 calls of a kernel returning six arrays."""
    r = _run(MEMO)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.split() == ["aot", "True", "0", "True", "['ndarray']"], r.stdout


def test_the_module_lies_under_the_source_key_and_the_key_covers_the_guard(aot, tmp_path):
    assert aot.parent.parent.parent == Path(_numba_cache.cache_dir() or "")
    assert aot.parent.parent.parent.name == _numba_cache.source_key()
    assert (aot.parent / _jit.MANIFEST).is_file() and any(aot.parent.glob(_jit.GUARD + ".*"))
    from tests.support.coldbuild import copy_package

    pkg = copy_package(tmp_path / "src")
    key = "from cableloop import _numba_cache; print(_numba_cache.source_key())"
    env = {"PYTHONPATH": str(tmp_path / "src"), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    before = _run(key, env, cwd=tmp_path).stdout.strip()
    assert before == _numba_cache.source_key()  # the copy's source is the checkout's
    guard = pkg / "_guard.c"
    guard.write_text(guard.read_text() + "\n/* edited */\n")
    after = _run(key, env, cwd=tmp_path).stdout.strip()
    assert after != before and len(after) == len(before) == 16


def test_the_real_time_drive_runs_numbas_jit():
    """``cableloop run`` prefers the JIT (the cycle counts, not the start-up), and so does
    ``cableloop warm``, which fills numba's cache for it."""
    from cableloop.cli import COMMANDS

    assert [c.name for c in COMMANDS if c.kernels and not c.aot] == ["run", "warm"]
    code = ("import sys; from cableloop import cli, _jit\n"
            "try:\n    cli.main(['run', '--help'])\nexcept SystemExit:\n    pass\n"
            "import cableloop.controller.law\n"
            "print(_jit.mode(), 'numba' in sys.modules)")
    assert _run(code).stdout.strip().splitlines()[-1] == "jit True"

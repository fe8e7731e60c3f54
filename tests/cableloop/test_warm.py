"""``cableloop warm`` and the compile notice: a warmed cache leaves a run nothing to compile,
a compile is announced, a kernel loaded from the cache is not."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cableloop import _numba_cache
from tests.conftest import CONFIGS, ROOT

CLI = [sys.executable, "-m", "cableloop"]


def _cli(*argv: str, env: dict[str, str] | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *argv], cwd=cwd, capture_output=True, text=True, timeout=900,
                          env={**os.environ, **(env or {})})


def _kernels_in_source() -> set[str]:
    """``module.function`` of every ``@njit`` kernel that is not only inlined into others."""
    names = set()
    for f in ("mechanism/fast.py", "controller/estimator.py", "controller/law.py", "controller/trajectory.py",
              "controller/preflight.py", "hil_sim/plant.py"):
        lines = (ROOT / f).read_text().splitlines()
        for i, line in enumerate(lines):
            if line.startswith("@njit") and 'inline="always"' not in line:
                names.add(f"{f.split('/')[1][:-3]}.{lines[i + 1].split('def ')[1].split('(')[0]}")
    return names


@pytest.mark.xdist_group("cold_build")
def test_after_warm_a_hil_run_compiles_nothing(cold_build):
    """On a cold cache of its own (a copy of the package, the same source): warm compiles the
    kernels, a HIL run then compiles none; and it writes the package's bytecode where Python's
    import would not (PYTHONDONTWRITEBYTECODE)."""
    r = cold_build.warm
    out = cold_build.warm_json()
    key = _numba_cache.source_key()  # of this checkout, computed here: the copy's is the same
    assert out["source_key"] == key and out["cache_dir"] == str(cold_build.cache / key)
    assert [run["config"] for run in out["runs"]] == [str(CONFIGS / "planar.toml")]
    assert set(out["compiled"]) == _kernels_in_source() | {"plant._tensions"}  # also called from Python
    assert _numba_cache.COMPILING in r.stderr
    assert out["bytecode"]["ok"] and out["bytecode"]["dirs"] >= 6, out["bytecode"]
    for f in ("controller/loop.py", "hil_sim/sim.py", "cli.py", "controller/preflight.py"):
        src = str(cold_build.pkg / f)
        assert any((cold_build.pyc / src.lstrip("/")).parent.glob(Path(src).stem + ".*.pyc")), f
    env, here = cold_build.env(), cold_build.src
    # every kernel a run uses is in the cache now: the run's own compile notice stays silent
    h = _cli("hil", str(CONFIGS / "spatial.toml"), "--periods", "1", "--ramp-periods", "1", "--json", env=env, cwd=here)
    assert h.returncode == 0, h.stderr[-3000:]
    assert "compil" not in h.stderr, h.stderr
    again = json.loads(_cli("warm", str(CONFIGS / "planar.toml"), "--json", env=env, cwd=here).stdout)
    assert again["compiled"] == [] and again["source_key"] == key
    # and the kernels a run calls were built ahead of time, once, into the keyed directory
    aot = out["aot"]
    assert aot["built"] and aot["exports"] >= 10 and aot["path"].startswith(out["cache_dir"] + "/aot/"), aot
    assert again["aot"] == {"path": aot["path"], "built": False, "seconds": 0.0}
    plain = _cli("warm", str(CONFIGS / "planar.toml"), "--no-aot", env=env, cwd=here)
    assert plain.returncode == 0 and plain.stdout.strip().endswith("; no ahead-of-time module (--no-aot)"), plain.stdout


PROBE = """
from cableloop import _numba_cache
from cableloop.controller.trajectory import _step5_nb
_numba_cache.announce_compiles(lambda m: print("NOTICE", m))
print("VALUE", _step5_nb(0.25))
"""


def test_a_compile_is_announced_once_and_a_cached_load_says_nothing(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def probe() -> list[str]:
        r = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        return r.stdout.splitlines()

    cold, warm = probe(), probe()
    s = 0.25
    value = f"VALUE {(s ** 3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2, 60 * s * (1 - s) * (1 - 2 * s))}"
    assert cold[0] == f"NOTICE {_numba_cache.COMPILING}"
    assert [x.split(" in ")[0] for x in cold[1:-1]] == ["NOTICE compiled trajectory._step5_nb"], cold
    assert cold[-1] == warm[-1] == value
    assert warm == [value], warm  # loaded from the cache: nothing announced


def test_warm_refuses_a_bad_config_before_compiling(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((CONFIGS / "planar.toml").read_text().replace("size = 0.30", "size = -0.30", 1))
    r = _cli("warm", str(CONFIGS / "planar.toml"), str(bad), "--json")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    err = json.loads(r.stdout)["error"]
    assert str(bad) in err and "mechanism.size" in err, err
    assert "compil" not in r.stderr  # refused before any run


def test_without_a_c_compiler_warm_reports_the_module_skipped_and_runs_use_numbas_cache(tmp_path):
    """The build's failure path: a cache with the kernels and no module, a compiler that fails
    (``CC=false``); warm says why and exits 0, and a run then starts on numba's cache."""
    import shutil

    from cableloop import _jit

    src = Path(_numba_cache.cache_dir() or "")
    # every kernel of this checkout in its cache (make venv did it; under a second if so)
    assert _cli("warm", str(CONFIGS / "planar.toml"), "--no-aot").returncode == 0
    dest = tmp_path / "cache" / src.name
    shutil.copytree(src, dest, ignore=lambda d, names: ["aot"] if Path(d) == src else [])
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache"), "CC": "false"}
    r = _cli("warm", str(CONFIGS / "planar.toml"), "--json", env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout)
    assert out["compiled"] == [] and out["aot"]["path"] is None and out["aot"]["built"] is False, out["aot"]
    assert "compiler" in out["aot"]["error"] and "no ahead-of-time kernels" in r.stderr, r.stderr[-2000:]
    assert _jit.aot_path(str(dest)) is not None and not _jit.aot_path(str(dest)).exists()
    from tests.cableloop.test_aot import HIL  # a short HIL run that reports the kernels' mode

    h = subprocess.run([sys.executable, "-c", HIL], cwd=ROOT, capture_output=True, text=True, timeout=900,
                       env={**os.environ, **env})
    assert h.returncode == 0 and h.stderr.strip().splitlines()[-1] == "MODE jit True", h.stderr[-2000:]
    assert "compil" not in h.stderr, h.stderr  # loaded from numba's cache, nothing compiled

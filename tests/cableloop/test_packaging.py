"""What `pip install .` puts into site-packages: the one import root `cableloop` (with its data
files) and the console script; no generic top-level module."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile

from cableloop import _numba_cache
from tests.conftest import ROOT


def test_the_wheel_installs_only_cableloop(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path), str(ROOT)],
                       capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert r.returncode == 0, r.stderr
    (wheel,) = tmp_path.glob("cableloop-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"cableloop"}
    for needed in ("cableloop/firmware_iface/cableloop.dbc", "cableloop/firmware_iface/PROTOCOL.md",
                   "cableloop/firmware_iface/c/cl_e2e.c", "cableloop/telemetry/static/dash.js",
                   "cableloop/controller/loop.py", "cableloop/app/compose.py", "cableloop/_guard.c",
                   "cableloop/_aot_mixin.c"):
        assert needed in names, needed
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "cableloop = cableloop.cli:entry" in zipfile.ZipFile(wheel).read(entry).decode()
    # installed, its compiled kernels are this checkout's: the same source key (the cache is shared)
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    key = subprocess.run([sys.executable, "-c", "import cableloop, sys; from cableloop import _numba_cache; "
                          "print(cableloop.__file__, _numba_cache.source_key())"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(site)})
    assert key.returncode == 0, key.stderr[-2000:]
    where, installed = key.stdout.split()
    assert where.startswith(str(site)) and installed == _numba_cache.source_key(), key.stdout


def test_the_console_script_runs_main_and_leaves_the_last_collection_out():
    """``cli.entry``: main's exit code, and every object frozen before the interpreter exits
    (its last collection would walk them all)."""
    code = ("import gc, sys\nfrom cableloop import cli\nsys.argv = ['cableloop', 'hil', '--no-such-option']\n"
            "try:\n    rc = cli.entry()\nexcept SystemExit as e:\n    rc = e.code\n"
            "print(rc, gc.get_freeze_count() > 1000, file=sys.stderr)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.stderr.strip().splitlines()[-1] == "2 True", r.stderr[-2000:]

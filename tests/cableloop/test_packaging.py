"""What `pip install .` puts into site-packages: the one import root `cableloop` (with its data
files) and the console script; no generic top-level module."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile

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
                   "cableloop/controller/loop.py", "cableloop/app/compose.py", "cableloop/_guard.c"):
        assert needed in names, needed
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "cableloop = cableloop.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()

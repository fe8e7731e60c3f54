"""`hil --trace FILE.csv`: one row per control cycle, consistent with the run's own summary."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import CONFIGS

BIN = str(Path(sys.executable).with_name("cableloop"))


def test_trace_has_every_cycle_and_reproduces_the_summarys_tracking(tmp_path):
    out = tmp_path / "trace.csv"
    r = subprocess.run([BIN, "hil", str(CONFIGS / "spatial.toml"), "--periods", "2", "--ramp-periods", "1",
                        "--trace", str(out), "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == s["cycles"] == s["trace"]["rows"]
    assert [int(x["cycle"]) for x in rows] == list(range(1, len(rows) + 1))
    t = np.array([float(x["t_s"]) for x in rows])
    assert np.all(np.diff(t) >= 0)
    force = np.array([x["force_mode"] == "1" for x in rows])

    def cols(name: str) -> np.ndarray:
        return np.array([[float(x[f"{name}_{a}"]) for a in "xyz"] for x in rows])[force]

    err = np.linalg.norm(cols("p_true") - cols("p_plan"), axis=1)
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(s["tracking_rms"]["truth"], rel=1e-9)
    est = np.linalg.norm(cols("p_est") - cols("p_true"), axis=1)
    assert np.sqrt(np.mean(est ** 2)) == pytest.approx(s["estimator_rms"], rel=1e-9)


def test_trace_that_is_neither_csv_nor_mcap_is_exit_2_before_anything_runs(tmp_path):
    r = subprocess.run([BIN, "hil", str(CONFIGS / "planar.toml"), "--trace", str(tmp_path / "t.txt"), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--trace" in json.loads(r.stdout)["error"] and not (tmp_path / "t.txt").exists()

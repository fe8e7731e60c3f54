"""The C node logic as firmware builds it: strict warnings, ASan/UBSan under a bounded random
driver, its braking profile against the plant's, its build keyed on its sources, a missing
compiler as a named exit-2 error, and `cableloop hil --node-impl c` tracking as the Python nodes do."""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from cableloop.firmware_iface import cbuild, cnode
from cableloop.hil_sim.plant import _safe_reference
from tests.conftest import CONFIGS, ROOT

C_DIR = cbuild.C_DIR
SOURCES = [str(C_DIR / s) for s in cbuild.NODE_SOURCES]
gcc = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(gcc is None, reason="gcc not installed")


@needs_gcc
def test_node_logic_compiles_clean_under_strict_warnings(tmp_path):
    for std in ("-std=c99", "-std=c11"):
        r = subprocess.run([gcc, std, *cbuild.STRICT_FLAGS[1:], "-Wshadow", "-Wstrict-prototypes", "-O2", "-c",
                            str(C_DIR / "cl_node.c"), f"-I{C_DIR}", "-o", str(tmp_path / "n.o")],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr


@needs_gcc
def test_port_skeleton_compiles_clean(tmp_path):
    r = subprocess.run([gcc, *cbuild.STRICT_FLAGS, "-O2", f"-I{C_DIR}", str(C_DIR / "ports/socketcan_node.c"),
                        *SOURCES, "-lm", "-o", str(tmp_path / "node")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    usage = subprocess.run([str(tmp_path / "node")], capture_output=True, text=True)
    assert usage.returncode == 2 and "usage" in usage.stderr


@needs_gcc
def test_sanitized_random_driver_finds_nothing(tmp_path):
    exe = tmp_path / "node_fuzz"
    build = [gcc, *cbuild.STRICT_FLAGS, "-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
             f"-I{C_DIR}", str(ROOT / "tests/firmware_iface/node_fuzz.c"), *SOURCES, "-lm", "-o", str(exe)]
    r = subprocess.run(build, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    env = {**os.environ, "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0", "UBSAN_OPTIONS": "print_stacktrace=1"}
    for seed in (1, 2, 3):
        r = subprocess.run([str(exe), "300000", str(seed)], capture_output=True, text=True, env=env, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        assert "runtime error" not in r.stderr and "Sanitizer" not in r.stderr, r.stderr
        assert "in force" in r.stdout and "braking: from 0.6 m/s to rest" in r.stdout


class _Profile(ctypes.Structure):
    _fields_ = [(k, ctypes.c_double) for k in ("x", "v", "a", "decel", "jerk")]


def test_c_braking_profile_is_the_plants_step_for_step():
    lib = cnode.library()
    lib.cl_safe_start.argtypes = [ctypes.POINTER(_Profile)] + [ctypes.c_double] * 5
    lib.cl_safe_step.argtypes = [ctypes.POINTER(_Profile), ctypes.c_double]
    step = _safe_reference.py_func  # the plant's reference, uncompiled: plain IEEE arithmetic
    rng = np.random.default_rng(7)
    for _ in range(60):
        v, a = rng.uniform(-1.5, 1.5), rng.uniform(-20, 20)
        decel, ramp, dt = rng.uniform(5, 30), rng.uniform(0.01, 0.1), rng.choice([1e-4, 1e-3])
        p = _Profile()
        lib.cl_safe_start(ctypes.byref(p), 0.1, v, a, decel, ramp)
        xh = np.array([[0.1], [v], [a], [decel], [decel / ramp]])
        jerk = decel / ramp
        peak = abs(v) + a * a / (2 * jerk)  # m/s: an entry acceleration along v first unwinds at the jerk limit
        bound = peak / decel + abs(a) / jerk + 3 * ramp  # s
        for _k in range(int(bound / dt) + 2):
            lib.cl_safe_step(ctypes.byref(p), dt)
            step(xh, 0, dt)
            assert (p.x, p.v, p.a) == pytest.approx((xh[0, 0], xh[1, 0], xh[2, 0]), rel=1e-12, abs=1e-15)
            if p.v == 0.0 and p.a == 0.0:
                break
        assert p.v == 0.0 and p.a == 0.0, f"not at rest within {bound:.3f} s"


def test_library_is_keyed_on_its_sources(tmp_path, monkeypatch):
    src = tmp_path / "c"
    shutil.copytree(C_DIR, src)
    monkeypatch.setattr(cbuild, "C_DIR", src)
    first = cbuild.build_node_library(tmp_path / "cache")
    assert cbuild.build_node_library(tmp_path / "cache") == first  # built once
    text = (src / "cl_node.c").read_text()
    (src / "cl_node.c").write_text(text.replace("#define COUNTER_RESYNC 3u", "#define COUNTER_RESYNC 4u"))
    second = cbuild.build_node_library(tmp_path / "cache")
    assert second != first and first.is_file() and second.is_file()


def test_no_compiler_is_a_named_error_exit_2_before_anything_moves(tmp_path):
    env = {**os.environ, "CC": "no-such-cc", "XDG_CACHE_HOME": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "cableloop", "hil", str(CONFIGS / "planar.toml"), "--node-impl", "c",
                        "--json"], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    out = json.loads(r.stdout)
    assert "C compiler" in out["error"] and "no-such-cc" in out["error"] and out["exit_code"] == 2


def _hil(impl: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "cableloop", "hil", str(CONFIGS / "spatial.toml"), "--node-impl", impl,
                        "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout)


def test_hil_with_c_nodes_tracks_as_the_python_nodes_do():
    py, c = _hil("python"), _hil("c")
    assert (py["sim"]["node_impl"], c["sim"]["node_impl"]) == ("python", "c")
    assert c["completed"] and c["estop"] is None and c["slack_events"] == 0
    # lockstep is deterministic and the two logics are one specification: the same run, bit for bit
    for key in ("tracking_rms", "tracking_max", "estimator_rms", "min_tension"):
        assert c[key] == py[key], key
    assert c["sim"]["node_states"] == py["sim"]["node_states"]

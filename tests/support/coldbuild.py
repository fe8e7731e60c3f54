"""A copy of the package and a cache of its own, filled from cold by ``cableloop warm``: the one
cold compile (numba's kernels and the ahead-of-time module, 20-60 s here) that the tests of the
cache and of ``warm`` share. Tests that use it are in the xdist group ``cold_build`` (one worker:
it is built once per run); a test that edits the copy restores it before it ends."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tests.conftest import CONFIGS, ROOT

SUBPACKAGES = ("mechanism", "controller", "hil_sim", "firmware_iface", "telemetry")


def copy_package(dst: Path) -> Path:
    """The ``cableloop`` package of this checkout under ``dst`` (its sources only: the same
    source key as the checkout's)."""
    pkg = dst / "cableloop"
    skip = shutil.ignore_patterns("__pycache__", "*.so", "*.o")
    shutil.copytree(ROOT / "cableloop", pkg, ignore=skip)
    for name in SUBPACKAGES:
        shutil.copytree(ROOT / name, pkg / name, ignore=skip)
    return pkg


def env(src: Path, cache: Path, **extra: str) -> dict[str, str]:
    """The environment of a process on the copy under ``src`` with the cache ``cache``."""
    return {**os.environ, "PYTHONPATH": str(src), "PKG": str(src), "NUMBA_CACHE_DIR": str(cache), **extra}


@dataclass(frozen=True)
class ColdBuild:
    src: Path
    """the directory holding the copy (``PYTHONPATH``)"""
    pkg: Path
    """the copy of the package"""
    cache: Path
    """its ``NUMBA_CACHE_DIR`` (the keyed directories inside)"""
    pyc: Path
    """``PYTHONPYCACHEPREFIX`` of the warm-up (it ran under ``PYTHONDONTWRITEBYTECODE``)"""
    warm: subprocess.CompletedProcess[str]
    """``cableloop warm configs/planar.toml --json`` on the cold cache"""

    def env(self, **extra: str) -> dict[str, str]:
        """The environment of a process on the copy and its cache."""
        return env(self.src, self.cache, **extra)

    def warm_json(self) -> dict[str, Any]:
        assert self.warm.returncode == 0, self.warm.stderr[-3000:]
        return dict(json.loads(self.warm.stdout))


def build(tmp: Path) -> ColdBuild:
    src, cache, pyc = tmp / "src", tmp / "cache", tmp / "pyc"
    pkg = copy_package(src)
    warm = subprocess.run([sys.executable, "-m", "cableloop", "warm", str(CONFIGS / "planar.toml"), "--json"],
                          cwd=src, env=env(src, cache, PYTHONDONTWRITEBYTECODE="1", PYTHONPYCACHEPREFIX=str(pyc)),
                          capture_output=True, text=True, timeout=900)
    return ColdBuild(src, pkg, cache, pyc, warm)

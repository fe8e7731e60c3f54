"""The CPU the kernels are compiled for (``cableloop._jit.default_target``): LLVM's generic CPU
unless the environment names one, in numba's codegen itself (what its cache is keyed on) and in
the ahead-of-time module's tag; ``NUMBA_CPU_NAME=host`` is the host's CPU under the host's tag."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.conftest import ROOT

PROBE = """
import json, os, sys
first = sys.argv[1] == "numba-first"
if first:
    import numba
import cableloop, cableloop.app.pytest_plugin
plain = os.environ.get("NUMBA_CPU_NAME")  # the package and the plugin alone: nothing set yet
from cableloop import _jit
from cableloop.controller import law  # a kernel module: on the module or on numba
from numba.core.registry import cpu_target
import llvmlite.binding as llvm
triple, name, features = cpu_target.target_context.codegen().magic_tuple()
print(json.dumps({"plain": plain, "env": os.environ.get("NUMBA_CPU_NAME"), "name": name, "features": features,
                  "host": llvm.get_host_cpu_name(), "tag": _jit.cpu_tag()}))
"""


def _probe(order: str = "cableloop-first", **env: str) -> dict[str, str]:
    base = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")}
    r = subprocess.run([sys.executable, "-c", PROBE, order], cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env={**base, **env})
    assert r.returncode == 0, r.stderr[-3000:]
    return dict(json.loads(r.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("aot", ["", "0"])
def test_by_default_numba_compiles_for_the_generic_cpu_and_the_module_is_tagged_so(aot):
    """On the ahead-of-time module or on numba's JIT alike; importing the package or its pytest
    plugin sets nothing (a test process of the user's own numba code keeps numba's default)."""
    out = _probe(CABLELOOP_AOT=aot)
    assert out["plain"] is None, out
    assert out["env"] == "generic"
    assert (out["name"], out["features"]) == ("generic", "")  # numba's cache key: no host feature in it
    assert out["tag"].startswith("generic-"), out


def test_a_cpu_named_in_the_environment_is_kept_and_host_is_tagged_by_the_host():
    host = _probe(NUMBA_CPU_NAME="host")
    assert host["env"] == "host" and host["name"] == "host" != host["host"]  # LLVM's name for the host's CPU
    assert host["features"] != ""  # and the host's flags, in numba's cache key
    # imported after numba, nothing is changed: numba's own default (the host), the same tag
    late = _probe("numba-first")
    assert late["env"] is None and late["name"] == host["host"]
    assert late["tag"] == host["tag"] and host["tag"].startswith("host-"), (late, host)
    other = _probe(NUMBA_CPU_NAME="x86-64-v2")
    assert other["name"] == "x86-64-v2" and other["tag"].startswith("x86-64-v2-")

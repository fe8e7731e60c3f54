"""``cableloop warm``: compile the numba kernels into the cache ahead of the first run.

Then the kernels a run calls are built once more ahead of time into one extension module
(``cableloop.app.aot_build``, in a process of its own on numba's JIT), which later runs load
instead of numba (``cableloop._jit``): half a second less start-up. Where that build cannot
be made (no C compiler or Python headers), runs load numba's cache.

A cold cache (after an install or any change to the package's source, ``cableloop._numba_cache``)
costs the first run that needs the kernels about half a minute of compiling on a small machine;
warmed, a run starts in about a second. One short lockstep HIL run per config compiles every kernel the
loop, the simulator and the estimator use (their signatures depend on the array types only, not
on the mechanism, so one config is enough; more only re-check).

It also byte-compiles the package's modules: Python's import writes ``__pycache__`` only where
it may (not under ``PYTHONDONTWRITEBYTECODE``, as on some CI images), and without it every
process compiles the package's source again (about 50 ms of each start-up here).
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import subprocess
import sys
import time
from typing import Any

from cableloop import _jit, _numba_cache
from cableloop.app import compose
from cableloop.jsonio import emit

__all__ = ["configure", "warm"]


def configure(p: argparse.ArgumentParser) -> None:
    p.description = ("Compile the numba kernels into the on-disk cache now (one short lockstep HIL run per "
                     "config), so that the first run after an install or an update starts in about a second "
                     "instead of compiling for about half a minute. The cache is keyed on the package's source: "
                     "run it again after changing the code.")
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="TOML config file(s) to run with")
    p.add_argument("--no-aot", action="store_true",
                   help="only numba's cache: no ahead-of-time module (built after the runs otherwise, ~15 s)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=_warm)


def warm(config: str) -> float:
    """Compile (or load) every kernel of a HIL run on ``config``: one steady period of the
    default sinusoid in lockstep; returns the wall time (s) it took."""
    from cableloop.app.control import build_trajectory, trajectory_defaults
    from cableloop.app.hil import run_hil

    t0 = time.perf_counter()
    rig = compose.load(config)
    args = argparse.Namespace(**{**trajectory_defaults(), "periods": 1, "ramp_periods": 1})
    run_hil(rig, build_trajectory(rig, args))
    return time.perf_counter() - t0


def bytecode() -> dict[str, Any]:
    """Byte-compile every module of the package's imported packages (``__pycache__`` beside the
    source, or under ``PYTHONPYCACHEPREFIX``): ``dirs``, ``ok`` (False where one could not be
    written, e.g. a read-only install: imports then compile the source in memory), ``seconds``."""
    t0 = time.perf_counter()
    dirs = sorted({d for name, m in list(sys.modules.items()) if name == "cableloop" or name.startswith("cableloop.")
                   for d in (getattr(m, "__path__", None) or [])})
    ok = all([compileall.compile_dir(d, maxlevels=0, quiet=2) for d in dirs])
    return {"dirs": len(dirs), "ok": bool(ok), "seconds": time.perf_counter() - t0}


def build_aot(configs: list[str]) -> dict[str, Any]:
    """The ahead-of-time module for this source and CPU: built now (in a process on numba's JIT)
    if there is none. Returns ``path``, ``built`` (now), ``seconds``, and ``error`` if it failed."""
    cache = _numba_cache.cache_dir()
    path = _jit.aot_path(cache)
    if cache is None or path is None:
        return {"path": None, "built": False, "seconds": 0.0, "error": "no writable cache directory or CPU tag"}
    if path.is_file():
        return {"path": str(path), "built": False, "seconds": 0.0}
    print("cableloop warm: building the kernels ahead of time (numba pycc, about 15 s)", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "cableloop.app.aot_build", *configs], capture_output=True, text=True,
                       env={**os.environ, "CABLELOOP_AOT": "0", "NUMBA_CACHE_DIR": cache})
    took = time.perf_counter() - t0
    if r.returncode != 0 or not path.is_file():
        reason = (r.stderr.strip().splitlines() or [f"exit {r.returncode}, no output"])[-1].strip()
        print(f"cableloop warm: no ahead-of-time kernels ({reason}); runs load numba's cache", file=sys.stderr,
              flush=True)
        return {"path": None, "built": False, "seconds": took, "error": reason}
    out = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"cableloop warm: {out['exports']} kernels built ahead of time in {took:.1f} s", file=sys.stderr, flush=True)
    return {"path": str(path), "built": True, "seconds": took, "exports": out["exports"]}


def _warm(args: argparse.Namespace) -> int:
    for cfg in args.configs:
        compose.load(cfg)  # every config checked before any compiling
    compiled = _numba_cache.announce_compiles(lambda m: print(f"cableloop: {m}", file=sys.stderr, flush=True))
    runs: list[dict[str, Any]] = []
    for cfg in args.configs:
        before = len(compiled)
        s = warm(cfg)
        runs.append({"config": cfg, "seconds": s, "compiled": compiled[before:]})
        print(f"cableloop warm: {cfg}: {len(compiled) - before} kernels compiled, {s:.1f} s", file=sys.stderr,
              flush=True)
    aot = None if args.no_aot else build_aot(list(args.configs))
    out = {"cache_dir": _numba_cache.cache_dir(), "source_key": _numba_cache.source_key(),
           "compiled": list(compiled), "seconds": sum(r["seconds"] for r in runs), "runs": runs, "aot": aot,
           "bytecode": bytecode()}
    if aot is None:
        ahead = "no ahead-of-time module (--no-aot)"
    elif aot.get("error"):
        ahead = f"no ahead-of-time module ({aot['error']})"
    else:
        ahead = f"ahead-of-time module {'built now' if aot['built'] else 'present'}: {aot['path']}"
    emit(out, args.json, f"kernels cached in {out['cache_dir']}: {len(compiled)} compiled now, "
                         f"{out['seconds']:.1f} s; {ahead}")
    return 0

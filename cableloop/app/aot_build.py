"""Build the ahead-of-time kernel module of this source and CPU (``cableloop._jit``).

``python -m cableloop.app.aot_build CONFIG...`` (``cableloop warm`` runs it): in a process on
numba's JIT, one short lockstep HIL run per config calls every kernel a run calls from Python;
each signature they were compiled for is exported through numba's ``pycc``: a one-line wrapper
per signature, so that the kernel and its callees keep their own options (``fastmath``,
``error_model``), for the CPU numba's JIT targets (the host's name and features, or
``NUMBA_CPU_NAME``/``NUMBA_CPU_FEATURES``).
numba's runtime mixin is linked in as ``_aot_mixin.c`` (its unpickling of constants memoised,
as on the JIT). ``_guard.c`` (argument checks in front of every exported function) is built beside it, and
``kernels.json`` names each kernel's symbols and argument specs. Everything goes into
``<keyed cache dir>/aot/<cpu tag>/`` in one rename. Prints one JSON object: ``path``,
``kernels``, ``exports``, ``seconds``."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["BuildFailed", "arg_spec", "build"]


class BuildFailed(RuntimeError):
    """The module could not be built (no compiler, headers, or nothing to export)."""


def arg_spec(args: tuple[Any, ...]) -> str | None:
    """The guard's spec of numba argument types (``_guard.c``), or None if one has no code."""
    from numba.core import types

    scalars = {types.float64: "f", types.int64: "i", types.boolean: "b"}
    arrays = {types.float64: "F", types.int64: "I", types.boolean: "B"}
    out = []
    for t in args:
        if t in scalars:
            out.append(scalars[t])
        elif (isinstance(t, types.Array) and t.dtype in arrays and t.layout == "C" and t.mutable and t.aligned
              and 1 <= t.ndim <= 9):
            out.append(f"{arrays[t.dtype]}{t.ndim}")
        else:
            return None
    return "".join(out)


def _build_guard(out: Path, module: Path) -> Path:
    """``_guard.c`` built into ``out`` under the name the loader looks for beside ``module``."""
    import numpy as np

    from cableloop import _jit
    from cableloop.firmware_iface.cbuild import find_compiler

    src = Path(_jit.__file__).with_name("_guard.c")
    target = out / _jit.guard_path(module).name
    cmd = [find_compiler(), "-O2", "-fPIC", "-shared", "-Wall", f"-I{sysconfig.get_paths()['include']}",
           f"-I{np.get_include()}", str(src), "-o", str(target)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildFailed(f"building {src.name} failed: {' '.join(r.stderr.split())[:400]}")
    return target


def _compiler_class() -> type:
    """numba's ``CC`` with ``_aot_mixin.c`` in place of numba's ``modulemixin.c`` (which it includes)."""
    import numba.pycc
    from numba.pycc import CC

    from cableloop import _jit

    class MemoCC(CC):
        def _get_mixin_sources(self) -> list[str]:
            own = str(Path(_jit.__file__).with_name("_aot_mixin.c"))
            # normalised: the compiler writes each object at build_dir + the source's path
            return [own if os.path.basename(s) == "modulemixin.c" else os.path.normpath(s)
                    for s in super()._get_mixin_sources()]

        def _compile_mixins(self, build_dir: str) -> list[str]:  # numba's, with pycc/ on the include path
            include = [*self._toolchain.get_python_include_dirs(), os.path.dirname(numba.pycc.__file__)]
            return list(self._toolchain.compile_objects(self._get_mixin_sources(), build_dir, include_dirs=include,
                                                        macros=self._get_mixin_defines(),
                                                        extra_cflags=self._get_extra_cflags()))

    return MemoCC


def build(configs: list[str], cache_dir: str) -> dict[str, Any]:
    """Run the configs on the JIT, export what they compiled, install it; returns the summary."""
    from numba.core import codegen

    from cableloop import _jit
    from cableloop.app.warm import warm

    if _jit.mode() != "jit":
        raise BuildFailed("the ahead-of-time build needs a process on numba's JIT (CABLELOOP_AOT=0)")
    dest = _jit.aot_path(cache_dir)
    if dest is None:
        raise BuildFailed("no CPU tag on this machine: nothing to build for")
    t0 = time.perf_counter()
    for c in configs:
        warm(c)
    # numba's AOT target names the CPU but not its features; the JIT passes both (the host's, or
    # NUMBA_CPU_FEATURES): the same here, so that both compile the same code.
    codegen.AOTCPUCodegen._customize_tm_features = lambda self: self._get_host_cpu_features()  # type: ignore[method-assign]
    dest.parent.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="building-", dir=dest.parent.parent))  # same file system: one rename
    try:
        cc = _compiler_class()(_jit.MODULE)
        cc.output_dir = str(work)
        cc.target_cpu = "host"  # numba's host CPU: NUMBA_CPU_NAME if set
        manifest: dict[str, list[list[str]]] = {}
        for name, k in _jit._kernels.items():
            d = k.dispatcher
            if d is None:
                continue
            for j, (args, cres) in enumerate(d.overloads.items()):
                spec = arg_spec(tuple(args))
                if spec is None:
                    continue
                sym = f"{_jit.symbol(name)}__{j}"
                params = ", ".join(f"a{i}" for i in range(len(args)))
                space: dict[str, Any] = {"_kernel": d}
                exec(f"def {sym}({params}):\n    return _kernel({params})\n", space)
                cc.export(sym, cres.signature)(space[sym])
                manifest.setdefault(name, []).append([sym, spec])
        if not manifest:
            raise BuildFailed("the warm-up runs compiled no kernel to export")
        cc.compile()
        _build_guard(work, dest)
        (work / _jit.MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True))
        try:
            os.replace(work, dest.parent)  # whole or not at all
        except OSError:
            if not dest.is_file():  # not another process's complete build of the same source
                raise
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"path": str(dest), "kernels": sorted(manifest), "exports": sum(len(v) for v in manifest.values()),
            "seconds": time.perf_counter() - t0}


def main(argv: list[str]) -> int:
    usage = ("usage: CABLELOOP_AOT=0 python -m cableloop.app.aot_build CONFIG...\n"
             "(what `cableloop warm` runs; prints one JSON object: path, kernels, exports, seconds)")
    if argv and argv[0] in ("-h", "--help"):
        print(usage)
        return 0
    cache_dir = os.environ.get("NUMBA_CACHE_DIR")
    if not argv or not cache_dir:
        print(usage, file=sys.stderr)
        return 2
    try:
        out = build(argv, cache_dir)
    except Exception as e:  # one line for `cableloop warm` to report: the runs then use numba's cache
        print(f"aot_build: {type(e).__name__}: {' '.join(str(e).split())[:600]}", file=sys.stderr)
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""``njit`` for the kernel modules: ahead-of-time code when the keyed cache has it, numba's JIT else.

A process that loads its kernels from numba's cache still imports numba (with its array
support, scipy.linalg) and relinks every kernel's object code: about half a second of each
run's start-up. ``cableloop warm`` therefore also builds the kernels a run calls into one
extension module (``cableloop.app.aot_build``, numba's ``pycc``) inside the source-keyed cache
directory (``cableloop._numba_cache``), one per CPU (its name and features: code built for one
CPU may not run on another). A process whose kernel modules find that module binds their
kernels to its functions and never imports numba; the module can only be stale if the
directory it lies in is, i.e. never.

A kernel the module does not export (a helper only other kernels call, or one the warm-up run
does not reach) is a :class:`Pending` stand-in: its first call moves the whole process to numba's
JIT (every kernel compiled or loaded from numba's cache, the kernel modules' globals rebound to
the dispatchers, so that kernels compiled from then on call kernels). ``CABLELOOP_AOT=0`` turns
the ahead-of-time module off; :func:`prefer_jit` does for one process (``cableloop run``, where
the cycle time counts and the start-up does not; ``cableloop warm``) unless ``CABLELOOP_AOT=1``.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import logging
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["njit", "Pending", "aot_path", "cpu_tag", "default_target", "DEFAULT_CPU", "mode", "symbol", "on_numba",
           "to_jit", "prefer_jit", "guard_path", "MODULE", "GUARD", "MANIFEST"]

log = logging.getLogger(__name__)

MODULE = "cableloop_kernels"
"""the extension module's name (its ``PyInit_`` symbol)"""
GUARD = "cableloop_guard"
"""the argument checks' module (``_guard.c``)"""
MANIFEST = "kernels.json"
"""kernel name -> [[symbol, argument spec], ...] of the exported signatures"""


@dataclass
class _Kernel:
    py_func: Callable[..., Any]
    options: dict[str, Any]
    dispatcher: Any = None


_kernels: dict[str, _Kernel] = {}  # "module.qualname" -> kernel, in definition order
_bound: dict[int, tuple[str, object]] = {}  # id of a binding handed out -> (kernel name, it)
_aot: ModuleType | None = None
_guard: ModuleType | None = None
_manifest: dict[str, list[tuple[str, str]]] = {}
_loaded = False
_numba: ModuleType | None = None
_hooks: list[Callable[[], None]] = []
_lock = threading.RLock()


def symbol(name: str) -> str:
    """The exported name of kernel ``module.qualname``."""
    module, _, qualname = name.rpartition(".")
    return module.replace(".", "_") + "__" + qualname


DEFAULT_CPU = "generic"
"""numba's target CPU unless ``NUMBA_CPU_NAME`` names one (:func:`default_target`)"""


def default_target() -> None:
    """Compile for LLVM's generic CPU of this architecture unless ``NUMBA_CPU_NAME`` is set.

    The kernels are scalar code over 2-3 carriages: the host's own target (AVX, FMA) runs them
    no faster (docs/benchmarks/startup_and_suite.md), and code built for the generic CPU runs on
    every CPU of the architecture, so one cache serves CI runners of any model and the emulated
    CPU of the SocketCAN VM. ``NUMBA_CPU_NAME=host`` compiles for the host instead. numba has
    one target per process: this is set when cableloop first needs its kernels' target (before
    it imports numba, or when it looks for the ahead-of-time module), not by importing the
    package (the pytest plugin loads into every test process of an environment). Left alone
    when numba was imported first: its codegen may hold the host's target already."""
    if os.environ.get("NUMBA_CPU_NAME") or "numba" in sys.modules:
        return
    os.environ["NUMBA_CPU_NAME"] = DEFAULT_CPU
    os.environ["NUMBA_CPU_FEATURES"] = ""


def cpu_tag() -> str | None:
    """Names the CPU compiled code is for: numba's ``NUMBA_CPU_NAME``/``NUMBA_CPU_FEATURES`` when
    they name one (``generic``, the default of :func:`default_target`), else the host's model
    and flags from ``/proc/cpuinfo`` (``NUMBA_CPU_NAME`` unset or ``host``: code for this very
    CPU, which another may not run); None where neither is known (no ahead-of-time module then).
    Fixes the process's target first (:func:`default_target`)."""
    default_target()
    name = os.environ.get("NUMBA_CPU_NAME")
    features = os.environ.get("NUMBA_CPU_FEATURES", "")
    if name and name != "host":
        text = f"{name}|{features}"
        label = name
    else:
        try:
            info = Path("/proc/cpuinfo").read_text().split("\n\n")[0]
        except OSError:
            return None
        keep = [ln for ln in info.splitlines() if ln.split(":")[0].strip() in ("vendor_id", "model name", "flags")]
        if not keep:
            return None
        text, label = "\n".join(keep) + (f"\n|{features}" if features else ""), "host"
    return f"{label}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"


def aot_path(cache_dir: str | None = None) -> Path | None:
    """Where the ahead-of-time module of this source and CPU lies (it may not exist), or None."""
    base = cache_dir or os.environ.get("NUMBA_CACHE_DIR")
    tag = cpu_tag()
    if not base or tag is None:
        return None
    return Path(base) / "aot" / tag / f"{MODULE}{importlib.machinery.EXTENSION_SUFFIXES[0]}"


def guard_path(module: Path) -> Path:
    """The argument checks' extension beside the module at ``module``."""
    return module.with_name(f"{GUARD}{importlib.machinery.EXTENSION_SUFFIXES[0]}")


def _extension(name: str, path: Path) -> ModuleType:
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    if spec is None:
        raise ImportError(f"no module spec for {path}")
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def _load() -> dict[str, list[tuple[str, str]]] | None:
    """The exported signatures (kernel name -> [(symbol, spec)]) with the module loaded, or None."""
    global _aot, _guard, _manifest, _loaded
    if _loaded:
        return _manifest if _aot is not None else None
    _loaded = True
    if os.environ.get("CABLELOOP_AOT", "1") == "0":
        return None
    path = aot_path()
    if path is None or not path.is_file():
        return None
    try:
        manifest = json.loads((path.parent / MANIFEST).read_text())
        guard = _extension(GUARD, guard_path(path))
        module = _extension(MODULE, path)
    except (OSError, ValueError, ImportError):  # a damaged or partial build: JIT it is
        return None
    _aot, _guard, _manifest = module, guard, {k: [(s, p) for s, p in v] for k, v in manifest.items()}
    return _manifest


def prefer_jit() -> None:
    """Use numba's JIT in this process even where an ahead-of-time module exists (before the
    first kernel module is imported): the module holds what the warm-up run calls, and a kernel
    it lacks would move a running control loop to the JIT in its first call (a stall of about a
    second). ``CABLELOOP_AOT=1`` overrides it (an emulated machine, where the start-up is what counts)."""
    global _loaded
    if not _kernels and os.environ.get("CABLELOOP_AOT") != "1":
        _loaded = True


def mode() -> str:
    """``aot`` if kernels are bound to the ahead-of-time module, else ``jit``."""
    return "aot" if _aot is not None else "jit"


def on_numba(hook: Callable[[], None]) -> None:
    """Run ``hook`` once numba is imported (now if it is): e.g. to listen for its compiles."""
    with _lock:
        if _numba is not None:
            hook()
        else:
            _hooks.append(hook)


def _import_numba() -> ModuleType:
    global _numba
    with _lock:
        if _numba is None:
            default_target()
            import numba

            _numba = numba
            for hook in _hooks:
                hook()
            _hooks.clear()
        return _numba


class Pending:
    """A kernel the ahead-of-time module does not export: its first call runs :func:`to_jit`."""

    def __init__(self, name: str, py_func: Callable[..., Any]) -> None:
        self.name = name
        self.py_func = py_func  # the source, as on a numba dispatcher
        self.__doc__ = py_func.__doc__

    def __call__(self, *args: Any) -> Any:
        if _aot is not None:
            log.info("kernel %s: no ahead-of-time build for these arguments; numba's JIT from now on", self.name)
        k = _kernels[self.name]
        if k.dispatcher is None:
            to_jit()
        return k.dispatcher(*args)

    def __repr__(self) -> str:
        return f"<Pending kernel {self.name}>"


def to_jit() -> None:
    """Move the process to numba's JIT: a dispatcher for every kernel defined so far (and every
    later one), rebound in the ``cableloop`` modules' globals where an AOT function or a
    :class:`Pending` stood."""
    global _aot
    with _lock:
        numba = _import_numba()
        for k in _kernels.values():
            if k.dispatcher is None:
                k.dispatcher = numba.njit(**k.options)(k.py_func)
        if _bound:
            for mod in [m for n, m in list(sys.modules.items()) if n.startswith("cableloop.") and m is not None]:
                space = vars(mod)
                for attr, value in list(space.items()):
                    hit = _bound.get(id(value))
                    if hit is not None and hit[1] is value:
                        space[attr] = _kernels[hit[0]].dispatcher
            _bound.clear()
        _aot = None


def njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit(**options)``, or the ahead-of-time build of the same function (see module);
    the result is typed ``Any``, as numba's dispatchers are."""

    def decorate(f: Callable[..., Any]) -> Any:
        name = f"{f.__module__}.{f.__qualname__}"
        with _lock:
            k = _kernels[name] = _Kernel(f, dict(options))
            exported = _load()
            if exported is None:
                k.dispatcher = _import_numba().njit(**options)(f)
                return k.dispatcher
            bound: Any = Pending(name, f)
            assert _aot is not None and _guard is not None
            for sym, spec in reversed(exported.get(name, [])):
                fn = getattr(_aot, sym, None)
                if fn is not None:  # else a damaged build: that signature goes to the JIT
                    bound = _guard.Guard(fn, spec, bound)
                    bound.py_func = f
            _bound[id(bound)] = (name, bound)
            return bound

    return decorate

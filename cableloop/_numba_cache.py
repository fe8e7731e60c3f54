"""Compiled kernels are cached on disk under a key of the whole package's source.

numba's own cache checks only the source file of the kernel it loads: a kernel that calls a
kernel in another module is not recompiled when only the callee changed, so an update could
run the old model unnoticed. Here every cached artefact lives in a directory named after a
hash of all of cableloop's Python and C sources (and numba's version): any change anywhere is a
fresh directory and a full recompile. Set before numba reads its configuration (the package's
``__init__``); a ``NUMBA_CACHE_DIR`` already set is used as the parent of the keyed directory.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["source_key", "configure", "cache_dir", "announce_compiles"]

KEEP = 3
"""keyed directories kept (the newest): an older checkout switched back to recompiles"""


def _package_roots() -> list[Path]:
    """The directories the ``cableloop`` package's modules load from (package-dir mapping: the
    design's folders are sub-packages of ``cableloop`` in any layout)."""
    here = Path(__file__).resolve().parent
    roots = {here}
    for name in ("mechanism", "controller", "hil_sim", "firmware_iface", "telemetry"):
        for cand in (here / name, here.parent / name):
            if (cand / "__init__.py").is_file():
                roots.add(cand.resolve())
                break
    return sorted(roots)


def source_key() -> str:
    """Hash of every ``.py`` and ``.c`` file of the package (path and content) and numba's version.
    Each file counts once, under its path in its sub-package, so a checkout (the sub-packages
    beside ``cableloop/``) and an installed wheel (inside it) of the same source share the key."""
    h = hashlib.sha256()
    try:
        h.update(metadata.version("numba").encode())
    except metadata.PackageNotFoundError:
        pass
    roots = _package_roots()
    for root in roots:
        nested = [r for r in roots if r != root and r.is_relative_to(root)]
        for f in sorted([*root.rglob("*.py"), *root.rglob("*.c")]):
            if "__pycache__" in f.parts or any(f.is_relative_to(r) for r in nested):
                continue
            h.update(str(f.relative_to(root.parent)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _is_key(name: str) -> bool:
    return len(name) == 16 and all(c in "0123456789abcdef" for c in name)


def configure() -> Path | None:
    """Point numba's cache at ``<parent>/<source key>`` and prune older keys; None if the
    parent cannot be written (numba then caches beside the sources, as it would anyway).
    A ``NUMBA_CACHE_DIR`` that is a keyed directory already (a parent process set it) is
    taken as the parent's: the key is recomputed, never nested."""
    key = source_key()
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        parent = Path(given).parent if _is_key(Path(given).name) else Path(given)
    else:
        parent = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "cableloop" / "numba"
    target = parent / key
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(target)
    if "numba" in sys.modules:  # imported before us: its configuration is read already
        from numba.core import config

        config.CACHE_DIR = str(target)  # type: ignore[attr-defined]
    _prune(parent, target)
    from cableloop._jit import on_numba

    on_numba(_install_locator)  # no numba import while kernels are ahead-of-time
    return target


def _install_locator() -> None:
    """numba's cache locator for the package's kernels, first in its list: the cache file's place
    inside the keyed directory follows the module's path in the package, not the checkout's
    absolute path (numba's default), so a fresh clone elsewhere, a CI runner's new workspace or
    the VM's view of the tree finds the kernels compiled for the same source."""
    from numba.core import caching, config

    roots = [(r, r.parent) for r in _package_roots()]
    # numba's names for these (with a leading underscore in older releases)
    names = vars(caching)
    base: Any = names.get("UserProvidedCacheLocator") or names["_UserProvidedCacheLocator"]
    impl: Any = names.get("CacheImpl") or names["_CacheImpl"]

    class PackageLocator(base):
        def __init__(self, py_func: Callable[..., object], py_file: str, rel: Path) -> None:
            super().__init__(py_func, py_file)
            self._cache_path = os.path.join(str(vars(config)["CACHE_DIR"]), "_".join(rel.parts) or "_")

        @classmethod
        def from_function(cls, py_func: Callable[..., object], py_file: str) -> PackageLocator | None:
            if not vars(config).get("CACHE_DIR") or not os.path.exists(py_file):
                return None
            here = Path(py_file).resolve().parent
            for root, top in roots:
                if here == root or root in here.parents:
                    self = cls(py_func, py_file, here.relative_to(top))
                    try:
                        self.ensure_cache_path()
                    except OSError:
                        return None
                    return self
            return None

    classes = impl._locator_classes
    if not any(c.__name__ == PackageLocator.__name__ for c in classes):
        classes.insert(0, PackageLocator)


def _prune(parent: Path, keep: Path) -> None:
    """Remove all but the ``KEEP`` newest keyed directories (16 hex digits) under ``parent``."""
    try:
        dirs = [d for d in parent.iterdir() if d.is_dir() and _is_key(d.name) and d != keep]
        dirs.sort(key=lambda d: d.stat().st_mtime, reverse=True)
        for d in dirs[KEEP - 1:]:
            shutil.rmtree(d, ignore_errors=True)
    except OSError:
        pass


def cache_dir() -> str | None:
    """The keyed directory numba caches into (``configure``), or None if it could not be set."""
    return os.environ.get("NUMBA_CACHE_DIR")


COMPILING = ("compiling the numba kernels: the first run after an install or a change to the source "
             "(about half a minute on a small machine; `cableloop warm CONFIG` does it ahead)")


_compiled: list[str] | None = None


def announce_compiles(write: Callable[[str], None]) -> list[str]:
    """Report numba's compiles in this process (cache misses; a kernel loaded from the cache says
    nothing) to ``write``: :data:`COMPILING` at the first, then each kernel as it is done, with
    its time. Returns the list the compiled kernels' names (``module.function``) are appended
    to; once per process (a second call returns the same list and keeps the first ``write``)."""
    global _compiled
    if _compiled is not None:
        return _compiled
    from cableloop._jit import on_numba

    done: list[str] = []
    _compiled = done
    on_numba(lambda: _listen(write, done))  # no numba import while kernels are ahead-of-time
    return done


def _listen(write: Callable[[str], None], done: list[str]) -> None:
    from numba.core import event

    class _Compiles(event.Listener):
        def __init__(self) -> None:
            self.started: list[float] = []  # nested: a kernel's callees compile inside it

        def on_start(self, ev: event.Event) -> None:
            if not done and not self.started:
                write(COMPILING)
            self.started.append(time.perf_counter())

        def on_end(self, ev: event.Event) -> None:
            t = time.perf_counter() - self.started.pop() if self.started else float("nan")
            f = ev.data["dispatcher"].py_func
            if f.__module__.startswith("cableloop."):  # numba's own overloads compile inside ours
                name = f"{f.__module__.rpartition('.')[2]}.{f.__qualname__}"
                done.append(name)
                write(f"compiled {name} in {t:.1f} s")

    event.register("numba:compile", _Compiles())

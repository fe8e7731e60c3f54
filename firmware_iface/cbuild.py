"""Build the C node logic (``c/cl_node.c`` with its codec) into a shared library on first use.

The library lands in ``$XDG_CACHE_HOME/cableloop/c/<key>/`` (default ``~/.cache``), keyed on
the sources, the compiler and its flags: a changed source is a new build, never a stale one.
The compiler is ``$CC`` or the first of ``cc``, ``gcc``, ``clang`` on the PATH.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from cableloop.errors import EXIT_USAGE, CableloopError

__all__ = ["C_DIR", "NODE_SOURCES", "STRICT_FLAGS", "BuildError", "find_compiler", "build_node_library", "build_port"]

C_DIR = Path(__file__).with_name("c")
NODE_SOURCES = ("cl_node.c", "cl_e2e.c", "cableloop_can.c")
HEADERS = ("cl_node.h", "cl_e2e.h", "cableloop_can.h")
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
"""the flags the node logic must compile clean under (the tests build with them)"""
LIB_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall")


class BuildError(CableloopError):
    """The C node logic could not be built (no compiler, or the compiler failed): exit 2, nothing moved."""

    exit_code = EXIT_USAGE


def find_compiler() -> str:
    """Path of the C compiler to use; BuildError naming what was looked for if none."""
    cc = os.environ.get("CC")
    candidates = [cc] if cc else ["cc", "gcc", "clang"]
    for c in candidates:
        path = shutil.which(c)
        if path:
            return path
    looked = f"$CC={cc!r}" if cc else "cc, gcc, clang"
    raise BuildError(f"node_impl = \"c\" needs a C compiler and none was found (looked for {looked}); "
                     "install one (e.g. apt install gcc) or use node_impl = \"python\"")


def _cache_root() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "cableloop" / "c"


def build_node_library(cache: Path | None = None) -> Path:
    """Path of ``libcl_node.so``, built now if this key has none yet."""
    cc = find_compiler()
    h = hashlib.sha256()
    h.update(cc.encode())
    h.update(" ".join(LIB_FLAGS).encode())
    for name in NODE_SOURCES + HEADERS:
        h.update(name.encode())
        h.update((C_DIR / name).read_bytes())
    target_dir = (cache or _cache_root()) / h.hexdigest()[:16]
    lib = target_dir / "libcl_node.so"
    if lib.is_file():
        return lib
    try:
        target_dir.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=target_dir)
    except OSError:  # a read-only cache (a VM over the host's tree): build into a private directory
        target_dir = Path(tempfile.mkdtemp(prefix="cableloop-c-"))
        lib = target_dir / "libcl_node.so"
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=target_dir)
    os.close(fd)
    cmd = [cc, *LIB_FLAGS, f"-I{C_DIR}", *(str(C_DIR / s) for s in NODE_SOURCES), "-o", tmp, "-lm"]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        Path(tmp).unlink(missing_ok=True)
        raise BuildError(f"{cc}: {e}") from None
    if res.returncode != 0:
        Path(tmp).unlink(missing_ok=True)
        raise BuildError(f"{cc} failed building the C node logic:\n{res.stderr.strip()}")
    os.replace(tmp, lib)  # atomic: a concurrent build finds a whole library or none
    return lib


def build_port(exe: Path) -> Path:
    """The example port (``c/ports/socketcan_node.c``: the node logic as a Linux process on a
    SocketCAN bus, ``exe CHANNEL NODE``) built into ``exe``; BuildError if it does not compile."""
    cmd = [find_compiler(), "-std=c99", "-O2", f"-I{C_DIR}", str(C_DIR / "ports" / "socketcan_node.c"),
           *(str(C_DIR / s) for s in NODE_SOURCES), "-lm", "-o", str(exe)]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise BuildError(f"{cmd[0]}: {e}") from None
    if res.returncode != 0:
        raise BuildError(f"building {exe.name} failed: {' '.join(res.stderr.split())[:400]}")
    return exe

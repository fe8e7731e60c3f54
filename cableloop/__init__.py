"""cableloop: control stack for spring-loaded cable-loop-driven parallel mechanisms."""

__all__ = ["__version__"]
__version__ = "0.1.0"

from cableloop import _numba_cache  # noqa: E402  (before any kernel module imports numba)

_numba_cache.configure()

"""cableloop: control stack for spring-loaded cable-loop-driven parallel mechanisms."""

__all__ = ["__version__"]
__version__ = "0.1.0"

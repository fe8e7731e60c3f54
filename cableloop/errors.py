"""The project's exception root and the exit codes the CLI maps them to."""

from __future__ import annotations

__all__ = ["CableloopError", "ConfigError", "InfeasibleError", "WorkspaceError", "EXIT_USAGE", "EXIT_INFEASIBLE",
           "EXIT_NODES", "EXIT_ESTOP", "EXIT_GUARD"]

EXIT_USAGE = 2
"""Bad input: config, arguments, positions or amplitudes outside what applies."""
EXIT_INFEASIBLE = 3
"""A trajectory refused by the pre-flight check."""
EXIT_NODES = 4
"""The nodes never became READY/ENABLED (nothing moved)."""
EXIT_ESTOP = 5
"""The run ended in an e-stop (reason in the summary and on stderr)."""
EXIT_GUARD = 6
"""The tension guard (or Ctrl-C/SIGTERM) ran the plan down to a stop before its end."""


class CableloopError(Exception):
    """Root of every error this project raises on purpose."""

    exit_code = 1


class ConfigError(CableloopError, ValueError):
    """A configuration value is missing, of the wrong type or out of range."""

    exit_code = EXIT_USAGE


class WorkspaceError(CableloopError, ValueError):
    """A position or path is outside the static workspace, or a request does not apply."""

    exit_code = EXIT_USAGE


class InfeasibleError(CableloopError):
    """A trajectory violates a limit (cable tension, force, stroke, frequency)."""

    exit_code = EXIT_INFEASIBLE

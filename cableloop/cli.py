"""``cableloop`` console command: the one table of subcommands.

Errors raised on purpose (:class:`~cableloop.errors.CableloopError`) are
printed as one line on stderr (and as ``{"error": …}`` with ``--json``) and
exit with their code: 2 for bad input, 3 for a refused trajectory.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import json
import logging
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from cableloop import __version__
from cableloop.errors import CableloopError

__all__ = ["COMMANDS", "Command", "build_parser", "main", "entry"]


@dataclass(frozen=True)
class Command:
    """One subcommand: its name, one-line help and ``module:function`` that adds its options."""

    name: str
    help: str
    configure: str
    kernels: bool = False
    """runs numba kernels: a compile (a cold cache) is announced on stderr"""
    aot: bool = True
    """its kernels may come from the ahead-of-time module (``cableloop._jit``); False: numba's JIT
    (``run``: the real-time drive of a robot, where the cycle counts and the start-up does not;
    ``warm``: it fills numba's cache, which ``run`` loads)"""


COMMANDS: tuple[Command, ...] = (
    Command("analyze", "the paper's analyses: frequency limits, modes, report",
            "cableloop.app.analyze:configure", kernels=True),
    Command("can", "the CAN protocol: bus load, monitor, logs, C codec", "cableloop.app.can:configure"),
    Command("sim", "run the HIL plant simulator behind virtual actuator nodes", "cableloop.app.sim:configure",
            kernels=True),
    Command("run", "drive the nodes in real time over CAN (hardware or a `cableloop sim`)",
            "cableloop.app.control:configure_run", kernels=True, aot=False),
    Command("hil", "controller + simulator together (in-process virtual CAN, lockstep)",
            "cableloop.app.control:configure_hil", kernels=True),
    Command("plan", "the fastest timing of a path that keeps every cable taut (TOPP-RA)",
            "cableloop.app.plan:configure", kernels=True),
    Command("identify", "measure the robot's masses, preloads, stiffness and friction; write a calibrated config",
            "cableloop.app.identify:configure", kernels=True),
    Command("warm", "compile the numba kernels ahead of the first run (after an install or an update)",
            "cableloop.app.warm:configure", kernels=True, aot=False),
    Command("echo", "print decoded telemetry for a key expression", "cableloop.app.telemetry:configure_echo"),
    Command("record", "store telemetry (MCAP or JSON lines) for replay, Foxglove and PlotJuggler",
            "cableloop.app.telemetry:configure_record"),
    Command("replay", "publish a recording again, with its timing (e.g. into the dashboard)",
            "cableloop.app.telemetry:configure_replay"),
    Command("router", "a zenoh router (interchangeable with zenohd)", "cableloop.app.telemetry:configure_router"),
    Command("dash", "live web dashboard (served on 127.0.0.1) of every robot on zenoh",
            "cableloop.app.telemetry:configure_dash"),
    Command("foxglove", "a Foxglove WebSocket server (Foxglove, PlotJuggler) of every robot on zenoh",
            "cableloop.app.telemetry:configure_foxglove"),
)


def _chosen(argv: Sequence[str] | None) -> str | None:
    """The subcommand named on the command line (the first word that is not an option: the
    global options take no values), or None."""
    words = sys.argv[1:] if argv is None else list(argv)
    first = next((w for w in words if not w.startswith("-")), None)
    return first if any(c.name == first for c in COMMANDS) else None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole parser; with ``only``, every subcommand is listed but only that one gets its
    options (its module imported): the others' imports are most of a run's start-up."""
    parser = argparse.ArgumentParser(
        prog="cableloop", description="Model, HIL simulator, controller and telemetry of the spring-loaded "
        "cable-loop-driven parallel mechanisms; `cableloop COMMAND --help` for each command.")
    parser.add_argument("--version", action="version", version=f"cableloop {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log on stderr: -v info, -vv debug (the cableloop logger only)")
    parser.add_argument("--can-debug", action="store_true",
                        help="also python-can's own debug log (one line per frame on the control path)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for cmd in COMMANDS:
        modname, _, func = cmd.configure.partition(":")
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help)
        if only is None or cmd.name == only:
            getattr(importlib.import_module(modname), func)(p)
    return parser


def _logging(verbose: int, can_debug: bool) -> None:
    """Warnings for everyone; ``-v``/``-vv`` raise only the ``cableloop`` logger."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if verbose:
        logging.getLogger("cableloop").setLevel(logging.DEBUG if verbose > 1 else logging.INFO)
    if can_debug:
        logging.getLogger("can").setLevel(logging.DEBUG)


def main(argv: Sequence[str] | None = None) -> int:
    chosen = _chosen(argv)
    if any(c.name == chosen and not c.aot for c in COMMANDS):
        from cableloop import _jit

        _jit.prefer_jit()
    parser = build_parser(chosen)
    args = parser.parse_args(argv)
    _logging(args.verbose, args.can_debug)
    if any(c.name == args.command and c.kernels for c in COMMANDS):
        from cableloop._numba_cache import announce_compiles

        announce_compiles(lambda m: print(f"cableloop: {m}", file=sys.stderr, flush=True))
    try:
        return int(args.func(args) or 0)
    except CableloopError as e:
        if getattr(args, "json", False):
            print(json.dumps({"error": str(e), "exit_code": e.exit_code}))
        print(f"cableloop {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # stdout closed by a reader such as `| head`: nothing left to tell it.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def entry() -> int:
    """The console script: :func:`main`, then an exit without the interpreter's last garbage
    collection over every object the command made (``gc.freeze``: 30-100 ms at the end of a
    HIL run). Nothing is left to it: each command closes its buses, sessions and files itself,
    and objects outside reference cycles are still freed at exit as usual."""
    try:
        return main()
    finally:
        gc.freeze()


if __name__ == "__main__":
    sys.exit(entry())

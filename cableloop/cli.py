"""``cableloop`` console command: each package registers its own subcommands.

Errors raised on purpose (:class:`~cableloop.errors.CableloopError`) are
printed as one line on stderr (and as ``{"error": …}`` with ``--json``) and
exit with their code: 2 for bad input, 3 for a refused trajectory.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import math
import sys
from typing import Sequence

from cableloop.errors import CableloopError

__all__ = ["main", "emit", "jsonable"]

# (module, attribute) per package; imported lazily so one package's missing
# optional dependency never breaks another's command.
_PACKAGES = ("mechanism.cli", "firmware_iface.cli", "hil_sim.cli", "controller.cli", "telemetry.cli")


def jsonable(x: object) -> object:
    """Strict JSON: NaN/inf become null, numpy values plain numbers, keys strings."""
    if hasattr(x, "tolist"):
        x = x.tolist()  # type: ignore[union-attr]
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    return x


def emit(obj: object, as_json: bool, text: str) -> None:
    """Print ``obj`` as one JSON object (NaN → null), or ``text`` for people."""
    if as_json:
        print(json.dumps(jsonable(obj), allow_nan=False, default=float))
    else:
        print(text)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cableloop", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for modname in _PACKAGES:
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as e:
            if e.name == modname:
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except CableloopError as e:
        if getattr(args, "json", False):
            print(json.dumps({"error": str(e), "exit_code": e.exit_code}))
        print(f"cableloop {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""A pytest plugin for HIL tests in the user's own CI (entry point ``pytest11``: active wherever
cableloop is installed).

Fixtures:

- ``cableloop_hil``: runs a HIL session (controller, bus, simulated plant, in one process,
  lockstep) and returns its :class:`~cableloop.app.hil.HilResult`; the trajectory as on the
  ``hil`` command line, an optional plant that differs from the config and faults::

      def test_tracks(cableloop_hil):
          r = cableloop_hil("configs/planar.toml", omega=8.0, periods=2)
          assert r.summary["completed"] and r.summary["slack_events"] == 0

- ``cableloop_vcan``: the name of a kernel SocketCAN channel (``--cableloop-vcan``, default
  ``vcan0``) that exists and is up; the test is skipped where there is none, or fails with
  ``--cableloop-require-vcan`` (a CI runner that must have one).

Options: ``--cableloop-plant TRUTH.toml`` runs every ``cableloop_hil`` session on that plant
unless the test names its own (one suite, a nominal and a mismatched CI job);
``--cableloop-node-impl c`` runs the virtual nodes on the firmware's C node logic
(``firmware_iface/c/cl_node.c``) unless the test names its own ``node_impl``.
"""

from __future__ import annotations

import argparse
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

__all__ = ["pytest_addoption"]


def pytest_addoption(parser: pytest.Parser) -> None:
    g = parser.getgroup("cableloop", "cableloop HIL fixtures")
    g.addoption("--cableloop-plant", default=None, metavar="TRUTH.toml",
                help="the simulated plant of every cableloop_hil session that names none")
    g.addoption("--cableloop-node-impl", default=None, choices=("python", "c"),
                help="the virtual nodes' logic of every cableloop_hil session that names none "
                     "(default: the config's [sim] node_impl)")
    g.addoption("--cableloop-vcan", default="vcan0", metavar="CHANNEL",
                help="the SocketCAN channel of the cableloop_vcan fixture (default vcan0)")
    g.addoption("--cableloop-require-vcan", action="store_true",
                help="fail, instead of skipping, tests that need a vcan channel where there is none")


def _trajectory_args(**kw: Any) -> argparse.Namespace:
    """The ``hil`` command line's trajectory options, with its defaults."""
    from cableloop.app.control import trajectory_defaults

    args = trajectory_defaults()
    unknown = sorted(set(kw) - set(args))
    if unknown:
        raise TypeError(f"cableloop_hil: unknown trajectory option {unknown[0]!r}; one of {sorted(args)}")
    args.update(kw)
    return argparse.Namespace(**args)


@pytest.fixture
def cableloop_hil(request: pytest.FixtureRequest) -> Callable[..., Any]:
    """``run(config, *, plant=None, faults=(), force=False, max_cycles=None, node_impl=None, **trajectory)``:
    one lockstep HIL session; ``node_impl`` ``"python"`` or ``"c"``; ``trajectory`` as ``hil``'s options
    (``direction``, ``amplitude``, ``omega``, ``periods``, ``ramp_periods``, ``to`` "X,Y[,Z]", ``move_time``,
    ``csv``). Refused
    plans raise :class:`~cableloop.errors.InfeasibleError`; bad input ``ConfigError``."""
    default_plant = request.config.getoption("--cableloop-plant")
    default_impl = request.config.getoption("--cableloop-node-impl")

    def run(config: str | Path, *, plant: str | Path | None = None, faults: tuple[str, ...] = (),
            force: bool = False, max_cycles: int | None = None, node_impl: str | None = None,
            **trajectory: Any) -> Any:
        from cableloop.app import compose
        from cableloop.app.control import build_trajectory
        from cableloop.app.hil import run_hil
        from cableloop.errors import ConfigError

        rig = compose.load(config, plant if plant is not None else default_plant)
        impl = node_impl if node_impl is not None else default_impl
        if impl not in (None, "python", "c"):
            raise ConfigError(f"cableloop_hil: node_impl: expected 'python' or 'c', got {impl!r}")
        rig = compose.with_node_impl(rig, impl)
        traj = build_trajectory(rig, _trajectory_args(**trajectory))
        return run_hil(rig, traj, force=force, faults=tuple(faults), max_cycles=max_cycles)

    return run


def _link_up(channel: str) -> bool:
    try:
        out = subprocess.run(["ip", "-brief", "link", "show", channel], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return out.returncode == 0 and ("UP" in out.stdout.split() or "UNKNOWN" in out.stdout.split())


@pytest.fixture
def cableloop_vcan(request: pytest.FixtureRequest) -> str:
    """A kernel SocketCAN channel that is up (skip, or fail with ``--cableloop-require-vcan``)."""
    channel = str(request.config.getoption("--cableloop-vcan"))
    if not _link_up(channel):
        msg = (f"no SocketCAN channel {channel!r} up (modprobe vcan; ip link add dev {channel} type vcan; "
               f"ip link set up {channel})")
        if request.config.getoption("--cableloop-require-vcan"):
            pytest.fail(msg)
        pytest.skip(msg)
    return channel

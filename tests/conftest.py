"""Shared fixtures: mechanisms for every test, and a check that no test leaves
a python-can virtual channel open (as python-can's own suite does)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cableloop.mechanism.geometry import Mechanism
from tests._gate import pytest_collection_finish  # noqa: F401  (the CABLELOOP_TEST_GATE hook)

pytest_plugins = ("pytester",)  # tests/cableloop/test_pytest_plugin.py runs pytest inside pytest

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"

FRICTION_KEYS = ("carriage_friction", "carriage_breakaway", "carriage_viscous")


def frictionless(cfg):
    """``cfg`` without carriage friction in the plant and in the controller: the shipped configs
    carry the lab build's, whose floor (Coulomb friction switching at the carriages' reversals)
    would hide a wrong model term from the tests of the model's own terms."""
    import dataclasses

    return dataclasses.replace(
        cfg, control=dataclasses.replace(cfg.control, carriage_friction=0.0, carriage_viscous=0.0),
        sim=dataclasses.replace(cfg.sim, carriage_friction=0.0, carriage_breakaway=None, carriage_viscous=0.0))


def frictionless_text(text: str) -> str:
    """A config file's text without its carriage friction (as :func:`frictionless`)."""
    return "\n".join(line for line in text.splitlines() if not line.startswith(FRICTION_KEYS)) + "\n"

MECHS = {
    "planar": Mechanism.planar(0.30, 0.25, 0.5, 20.0, 0.0),
    "planar_k+": Mechanism.planar(0.30, 0.25, 0.5, 20.0, 40.0),
    "planar_k-": Mechanism.planar(1.0, 1.0, 1.0, 1.0, -0.5),
    "spatial": Mechanism.spatial(0.50, 0.3, 0.6, 30.0, 0.0),
    "spatial_k+": Mechanism.spatial(1.0, 1.0, 0.5, 10.0, 3.0),
    "spatial_k-": Mechanism.spatial(0.5, 0.3, 0.5, 20.0, -10.0),
}


# Modules whose tests time real processes, sockets or the wall clock, or share the one kernel
# vcan bus: under pytest-xdist (scripts/test.sh runs `-n auto --dist loadgroup`) they run one at
# a time on one worker, beside the other worker's CPU-bound tests, never beside each other.
SERIAL_MODULES = frozenset({
    "controller/test_bench_neighbour.py", "controller/test_bench_stats.py",
    "controller/test_rt_budget.py", "controller/test_stall.py", "controller/test_supervision.py",
    "controller/test_timing.py", "firmware_iface/test_bus.py", "firmware_iface/test_can_nodes.py",
    "hil_sim/test_safe_state.py", "integration/test_cross_process.py",
    "integration/test_socketcan_hil.py", "telemetry/test_dash_ux.py",
    "telemetry/test_foxglove_mcap.py", "telemetry/test_guard.py", "telemetry/test_telemetry.py",
    "telemetry/test_tools.py", "telemetry/test_zenoh_security.py",
})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Put the tests of :data:`SERIAL_MODULES` in one xdist group (a no-op without xdist)."""
    here = Path(__file__).resolve().parent
    for item in items:
        try:
            rel = item.path.resolve().relative_to(here).as_posix()
        except ValueError:
            continue
        if rel in SERIAL_MODULES:
            item.add_marker(pytest.mark.xdist_group("serial"))


@pytest.fixture(params=sorted(MECHS))
def mech(request: pytest.FixtureRequest) -> Mechanism:
    return MECHS[request.param]


@pytest.fixture(params=("python", "c"))
def node_impl(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run the test with every simulator's nodes in this implementation of the node logic
    (``firmware_iface/node.py`` or the firmware's ``c/cl_node.c``); a simulator built with another
    one fails the test."""
    from cableloop.hil_sim.sim import Simulator

    impl = request.param
    init = Simulator.__init__
    built: list[str] = []

    def patched(self, *args, node_impl=None, **kw):
        init(self, *args, node_impl=impl if node_impl is None else node_impl, **kw)
        built.append(self.bank.impl)

    monkeypatch.setattr(Simulator, "__init__", patched)
    yield impl
    assert set(built) <= {impl}, f"simulators ran {set(built)}, the test asked for {impl}"


@pytest.fixture(autouse=True)
def _no_leaked_virtual_channels():
    yield
    try:
        from can.interfaces import virtual
    except ImportError:  # pragma: no cover
        return
    leaked = {k: v for k, v in virtual.channels.items() if v}
    virtual.channels.clear()
    assert not leaked, f"test left python-can virtual channels open: {list(leaked)}"


# ---------------------------------------------------------------- CAN backends
import os
import uuid

import can


def _socketcan_channel() -> str | None:
    ch = os.environ.get("CABLELOOP_SOCKETCAN", "vcan0")
    try:
        can.Bus(interface="socketcan", channel=ch).shutdown()
        return ch
    except (OSError, can.CanError, ImportError):
        return None


SOCKETCAN = _socketcan_channel()
BACKENDS = ["virtual"] + (["socketcan"] if SOCKETCAN else [])
if os.environ.get("CABLELOOP_REQUIRE_SOCKETCAN") == "1" and not SOCKETCAN:
    raise RuntimeError("CABLELOOP_REQUIRE_SOCKETCAN=1 but SocketCAN vcan is not available")


@pytest.fixture(params=BACKENDS)
def bus_factory(request: pytest.FixtureRequest):
    """Opens buses that all see each other: python-can virtual, or real SocketCAN vcan."""
    opened: list[can.BusABC] = []
    channel = f"t-{uuid.uuid4().hex[:8]}"

    def make() -> can.BusABC:
        if request.param == "virtual":
            b = can.Bus(interface="virtual", channel=channel)
        else:
            b = can.Bus(interface="socketcan", channel=SOCKETCAN)
        opened.append(b)
        return b

    make.backend = request.param  # type: ignore[attr-defined]
    yield make
    for b in opened:
        b.shutdown()

"""Real-time factor of the HIL simulator in lockstep (spatial, 10 kHz physics), one core.

Figures:
- the plant alone (numba RK4 kernel);
- the simulator in lockstep over the in-process bus (its share of the loop:
  receiving the CMD, physics, nodes, sensors, sending FB/STATUS), with the
  controller side (a BusMaster sending CMD and draining feedback) timed apart;
- the same over python-can's stock ``VirtualBus`` (deep copy per frame), to
  show what ``LeanVirtualBus`` buys.
Usage: .venv/bin/python scripts/bench_sim.py [--seconds S] [--json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import can

from cableloop.config import load_config
from firmware_iface.leanbus import LeanVirtualBus
from firmware_iface.master import BusMaster
from firmware_iface.states import Mode, State
from hil_sim.sim import Simulator

ROOT = Path(__file__).resolve().parent.parent


def _loop(cfg, make_bus, seconds: float) -> tuple[float, float]:
    """(simulator RTF, whole loop RTF) over buses from ``make_bus``."""
    with make_bus() as b1, make_bus() as b2:
        sim = Simulator(cfg, b1)
        m = BusMaster(b2, [1, 2, 3])
        while not m.all_in(State.READY):
            sim.step(0.001)
            m.drain()
        m.enable()
        while not m.all_in(State.ENABLED):
            sim.step(0.001)
            m.drain()
        n = int(seconds * cfg.control.rate)
        t_sim = 0.0
        clock = time.perf_counter
        t0 = clock()
        for _ in range(n):
            m.send_command(m.modes(Mode.FORCE), [0.0, 0.0, 0.0])
            ts = clock()
            while sim.step(0.0):
                pass
            t_sim += clock() - ts
            m.drain()
        total = clock() - t0
    return seconds / t_sim, seconds / total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args()
    cfg = load_config(ROOT / "configs/spatial.toml")
    with LeanVirtualBus(channel="bench-warm") as b:
        sim = Simulator(cfg, b)
        sim.plant.advance(0.01)  # JIT warm-up
        t0 = time.perf_counter()
        for _ in range(int(a.seconds * 1000)):
            sim.plant.advance(1e-3)
        plant_rtf = a.seconds / (time.perf_counter() - t0)
    lean = _loop(cfg, lambda: LeanVirtualBus(channel="bench-lean"), a.seconds)
    stock = _loop(cfg, lambda: can.Bus(interface="virtual", channel="bench-stock"), a.seconds)
    out = {"physics_rate_hz": cfg.sim.physics_rate, "simulated_s": a.seconds,
           "plant_real_time_factor": plant_rtf,
           "simulator_real_time_factor": lean[0], "loop_with_master_real_time_factor": lean[1],
           "simulator_real_time_factor_stock_virtual": stock[0],
           "loop_with_master_real_time_factor_stock_virtual": stock[1]}
    if a.json:
        print(json.dumps(out))
    else:
        print(f"plant alone:                     {plant_rtf:6.1f}x real time\n"
              f"simulator (lean virtual bus):    {lean[0]:6.1f}x   whole loop incl. master: {lean[1]:5.1f}x\n"
              f"simulator (stock VirtualBus):    {stock[0]:6.1f}x   whole loop incl. master: {stock[1]:5.1f}x")


if __name__ == "__main__":
    main()

"""Real-time factor of the HIL simulator in lockstep (spatial, 10 kHz physics).

Two figures: the plant alone (RK4 kernel), and the full loop over python-can's
virtual bus (BusMaster sends CMD, the virtual nodes answer) on one core.
Usage: .venv/bin/python scripts/bench_sim.py [--seconds S] [--json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import can

from cableloop.config import load_config
from firmware_iface.master import BusMaster
from firmware_iface.states import Mode, State
from hil_sim.sim import Simulator

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    cfg = load_config(ROOT / "configs/spatial.toml")
    with can.Bus(interface="virtual", channel="bench") as b1, can.Bus(interface="virtual", channel="bench") as b2:
        sim = Simulator(cfg, b1)
        m = BusMaster(b2, [1, 2, 3])
        sim.plant.advance(0.01)  # JIT warm-up
        t0 = time.perf_counter()
        for _ in range(int(a.seconds * 1000)):
            sim.plant.advance(1e-3)
        plant_rtf = a.seconds / (time.perf_counter() - t0)
        while not m.all_in(State.READY):
            sim.step(0.001)
            m.drain()
        m.enable()
        while not m.all_in(State.ENABLED):
            sim.step(0.001)
            m.drain()
        n = int(a.seconds * cfg.control.rate)
        t0 = time.perf_counter()
        for _ in range(n):
            m.send_command(m.modes(Mode.FORCE), [0.0, 0.0, 0.0])
            while sim.step(0.0):
                pass
            m.drain()
        loop_rtf = a.seconds / (time.perf_counter() - t0)
    out = {"physics_rate_hz": cfg.sim.physics_rate, "plant_real_time_factor": plant_rtf,
           "lockstep_with_bus_real_time_factor": loop_rtf, "simulated_s": a.seconds}
    print(json.dumps(out) if a.json else
          f"plant alone: {plant_rtf:.1f}x real time; lockstep incl. CAN + nodes + master: {loop_rtf:.1f}x")


if __name__ == "__main__":
    main()

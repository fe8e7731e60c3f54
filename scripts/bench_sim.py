"""Real-time factor of the HIL simulator in lockstep (spatial, 10 kHz physics), one core.

Figures:
- the plant alone (numba RK4 kernel);
- the simulator in lockstep over the in-process bus (its share of the loop:
  receiving the CMD, physics, nodes, sensors, sending FB/STATUS), with the
  controller side (a BusMaster sending CMD and draining feedback) timed apart;
- the same over python-can's stock ``VirtualBus`` (deep copy per frame), to
  show what ``LeanVirtualBus`` buys.

This machine's speed drifts by ±30 % within a minute (a shared VM), so the
three are measured in short interleaved chunks (``--chunk`` simulated seconds
each, round robin) and reported as the median and the 10th/90th percentile of
the chunks, plus the simulator's time as a multiple of the plant's in the same
rounds (a ratio the drift cancels from).
Usage: .venv/bin/python scripts/bench_sim.py [--seconds S] [--chunk C] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np

from cableloop.app import compose
from cableloop.config import Config, load_config
from cableloop.firmware_iface.leanbus import LeanVirtualBus
from cableloop.firmware_iface.master import BusMaster
from cableloop.firmware_iface.states import Mode, State
from cableloop.hil_sim.sim import Simulator

ROOT = Path(__file__).resolve().parent.parent


class _Rig:
    """A simulator and a master on two buses of one channel, nodes enabled."""

    def __init__(self, cfg: Config, make_bus: Callable[[], can.BusABC], node_impl: str = "python") -> None:
        self.b1, self.b2 = make_bus(), make_bus()
        self.sim = compose.simulator(compose.build(cfg), self.b1, node_impl=node_impl)
        self.m = BusMaster(self.b2, [1, 2, 3])
        while not self.m.all_in(State.READY):
            self.sim.step(0.001)
            self.m.drain()
        self.m.enable()
        while not self.m.all_in(State.ENABLED):
            self.sim.step(0.001)
            self.m.drain()
        self.rate = cfg.control.rate

    def chunk(self, seconds: float) -> tuple[float, float]:
        """(simulator wall time, whole-loop wall time) for ``seconds`` simulated."""
        m, sim, clock = self.m, self.sim, time.perf_counter
        modes, zero = m.modes(Mode.FORCE), [0.0, 0.0, 0.0]
        t_sim = 0.0
        t0 = clock()
        for _ in range(int(seconds * self.rate)):
            m.send_command(modes, zero)
            ts = clock()
            while sim.step(0.0):
                pass
            t_sim += clock() - ts
            m.drain()
        return t_sim, clock() - t0

    def close(self) -> None:
        self.b1.shutdown()
        self.b2.shutdown()


def _plant_chunk(sim: Simulator, seconds: float) -> float:
    t0 = time.perf_counter()
    for _ in range(int(seconds * 1000)):
        sim.plant.advance(1e-3)
    return time.perf_counter() - t0


def _pct(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs)
    return {"p10": float(np.percentile(a, 10)), "median": float(np.median(a)), "p90": float(np.percentile(a, 90))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per configuration")
    ap.add_argument("--chunk", type=float, default=0.5, help="simulated seconds per chunk")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args()
    if a.seconds <= 0 or not 0 < a.chunk <= a.seconds:
        ap.error("--seconds and --chunk must be positive, --chunk <= --seconds")
    cfg = load_config(ROOT / "configs/spatial.toml")
    lean = _Rig(cfg, lambda: LeanVirtualBus(channel="bench-lean"))
    stock = _Rig(cfg, lambda: can.Bus(interface="virtual", channel="bench-stock"))
    lean_c = _Rig(cfg, lambda: LeanVirtualBus(channel="bench-lean-c"), node_impl="c")
    plant_sim = compose.simulator(compose.build(cfg), LeanVirtualBus(channel="bench-plant"))
    rounds = max(1, int(round(a.seconds / a.chunk)))
    rtf: dict[str, list[float]] = {k: [] for k in ("plant", "sim", "loop", "sim_stock", "loop_stock", "ratio",
                                                   "sim_c", "loop_c", "c_over_python")}
    for r in range(rounds):
        tp = _plant_chunk(plant_sim, a.chunk)
        ts, tl = lean.chunk(a.chunk)
        tss, tls = stock.chunk(a.chunk)
        tsc, tlc = lean_c.chunk(a.chunk)
        for k, t in (("plant", tp), ("sim", ts), ("loop", tl), ("sim_stock", tss), ("loop_stock", tls),
                     ("sim_c", tsc), ("loop_c", tlc)):
            rtf[k].append(a.chunk / t)
        rtf["ratio"].append(ts / tp)
        rtf["c_over_python"].append(tsc / ts)
        if not a.json:
            print(f"\r  round {r + 1}/{rounds}", end="", file=sys.stderr, flush=True)
    if not a.json:
        print(file=sys.stderr)
    lean.close()
    stock.close()
    lean_c.close()
    plant_sim.bus.shutdown()
    out = {"physics_rate_hz": cfg.sim.physics_rate, "simulated_s_each": rounds * a.chunk, "chunk_s": a.chunk,
           "plant_real_time_factor": _pct(rtf["plant"]),
           "simulator_real_time_factor": _pct(rtf["sim"]),
           "loop_with_master_real_time_factor": _pct(rtf["loop"]),
           "simulator_real_time_factor_stock_virtual": _pct(rtf["sim_stock"]),
           "loop_with_master_real_time_factor_stock_virtual": _pct(rtf["loop_stock"]),
           "simulator_time_over_plant_time": _pct(rtf["ratio"]),
           "simulator_real_time_factor_c_nodes": _pct(rtf["sim_c"]),
           "loop_with_master_real_time_factor_c_nodes": _pct(rtf["loop_c"]),
           "c_nodes_simulator_time_over_python_nodes": _pct(rtf["c_over_python"])}
    if a.json:
        print(json.dumps(out))
        return

    def row(label: str, key: str) -> str:
        p = out[key]
        return f"{label:34s} {p['median']:6.1f}x  (p10 {p['p10']:5.1f}, p90 {p['p90']:5.1f})"

    print(f"real-time factor, median of {rounds} interleaved chunks of {a.chunk:g} s:")
    print(row("plant alone", "plant_real_time_factor"))
    print(row("simulator (lean virtual bus)", "simulator_real_time_factor"))
    print(row("  whole loop incl. master", "loop_with_master_real_time_factor"))
    print(row("simulator (stock VirtualBus)", "simulator_real_time_factor_stock_virtual"))
    print(row("  whole loop incl. master", "loop_with_master_real_time_factor_stock_virtual"))
    print(row("simulator, C nodes (lean bus)", "simulator_real_time_factor_c_nodes"))
    print(row("  whole loop incl. master", "loop_with_master_real_time_factor_c_nodes"))
    q = out["simulator_time_over_plant_time"]
    print(f"simulator time / plant time:       {q['median']:6.2f}   (p10 {q['p10']:.2f}, p90 {q['p90']:.2f})")
    q = out["c_nodes_simulator_time_over_python_nodes"]
    print(f"simulator time, C / Python nodes:  {q['median']:6.2f}   (p10 {q['p10']:.2f}, p90 {q['p90']:.2f})")


if __name__ == "__main__":
    main()

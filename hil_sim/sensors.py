"""The nodes' sensors: encoder ``lm`` (quantised, noisy) and spring deflection ``δ`` (noisy),
each with its offset (and the spring sensor's gain) of ``[sim]``,
with latency, the sensor faults (``jump``, ``freeze``) and the wire's ranges (a sensor at its
end stop reads its end value: the FB signals' DBC ranges)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from cableloop.config import SimSection, per_actuator
from cableloop.firmware_iface.frames import signal_range
from cableloop.hil_sim.faults import FaultSpec

__all__ = ["Sensors", "LM_RANGE", "DELTA_RANGE"]

LM_RANGE = signal_range("FB1", "Position")  # m
DELTA_RANGE = signal_range("FB1", "Deflection")  # m


class Sensors:
    """The ``n`` nodes' sensors on a plant of dimension ``d`` (state layout of ``hil_sim.plant``)."""

    def __init__(self, sim: SimSection, n: int, d: int, rng: np.random.Generator) -> None:
        """``rng``: the simulator's generator (one stream for noise and faults: runs repeat)."""
        self.p, self.n, self.d, self.rng = sim, n, d, rng
        self._lm_off = list(per_actuator(sim.encoder_offset, n))
        self._de_off = list(per_actuator(sim.deflection_offset, n))
        self._de_gain = list(per_actuator(sim.deflection_gain, n, 1.0))
        self._history: list[tuple[list[float], list[float]]] = []
        self._z: list[float] = []
        self._zi = 0
        self._frozen: dict[tuple[int, str], float] = {}

    def _normals(self, k: int) -> list[float]:
        """``k`` standard normal draws, from a block drawn ahead (one rng call per 4096)."""
        if self._zi + k > len(self._z):
            self._z, self._zi = self.rng.standard_normal(max(4096, k)).tolist(), 0
        self._zi += k
        return self._z[self._zi - k: self._zi]

    def read(self, yl: list[float], back: float = 0.0, jumps: Iterable[FaultSpec] = (),
             freezes: Iterable[FaultSpec] = ()) -> tuple[list[float], list[float]]:
        """``(lm, δ)`` of every node (m).

        ``yl``: the plant state as a list (``plant.y.tolist()``). ``back`` (s): sample the
        state that long before ``plant.t`` (first order; negative: after it), i.e. at the
        SYNC's reception instant as firmware sampling in its RX interrupt does: the realtime
        mode passes the kernel-timestamped latency plus the physics grid's offset, so neither
        process scheduling nor the step size jitters the sampling instant. ``jumps``,
        ``freezes``: the sensor faults active now. Scalar Python on purpose: numpy's per-call
        overhead dominates at n = 2-3."""
        s, n = self.p, self.n
        ox = 2 * self.d
        oh = ox + 2 * n
        if back != 0.0:
            x = [yl[ox + i] - back * yl[ox + n + i] for i in range(n)]
            h = [yl[oh + i] - back * yl[oh + n + i] for i in range(n)]
        else:
            x, h = yl[ox: ox + n], yl[oh: oh + n]
        if s.latency_cycles:
            self._history.append((x, h))
            if len(self._history) > s.latency_cycles + 1:
                self._history.pop(0)
            x, h = self._history[0]
        z = self._normals(2 * n)
        q, sl, sd = s.encoder_resolution, s.noise_lm, s.noise_delta
        lo, do, dg = self._lm_off, self._de_off, self._de_gain
        lm = [round((x[i] + lo[i] + sl * z[i]) / q) * q for i in range(n)]
        de = [dg[i] * h[i] + do[i] + sd * z[n + i] for i in range(n)]
        for f in jumps:
            i = int(f["node"]) - 1
            (lm if f["sensor"] == "lm" else de)[i] += float(f["size"])
        for f in freezes:
            i, which = int(f["node"]) - 1, str(f["sensor"])
            arr = lm if which == "lm" else de
            arr[i] = self._frozen.setdefault((i, which), float(arr[i]))
        (l0, l1), (d0, d1) = LM_RANGE, DELTA_RANGE
        return [l0 if v < l0 else l1 if v > l1 else v for v in lm], [d0 if v < d0 else d1 if v > d1 else v for v in de]

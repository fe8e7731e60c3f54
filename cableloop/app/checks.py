"""The pre-flight as the commands run it: refused point-to-point moves come with their fix; a
cycle that cannot fit on the bus is refused before the bus is opened."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cableloop.config import Config, ControlSection
from cableloop.controller.preflight import PreflightReport, preflight
from cableloop.controller.timing import FEEDBACK_WAIT
from cableloop.controller.trajectory import Trajectory
from cableloop.errors import ConfigError
from cableloop.firmware_iface.bus import BusChoice, has_wire, resolve_bus, socketcan_bit_rates
from cableloop.firmware_iface.busload import cycle_window
from cableloop.mechanism.geometry import Mechanism

__all__ = ["checked_preflight", "BusTiming", "check_bus_timing"]


def checked_preflight(mech: Mechanism, ctl: ControlSection, traj: Trajectory) -> PreflightReport:
    """:func:`preflight`; when it refuses a quintic move for a force limit, the report also names the
    shortest feasible ``--move-time`` and the time-optimal duration (the planner is imported only then)."""
    rep = preflight(mech, ctl, traj)
    if not rep.ok:
        from cableloop.controller.planner import offer_fix

        rep = offer_fix(mech, ctl, traj, rep)
    return rep


@dataclass(frozen=True)
class BusTiming:
    """One cycle's frames against the feedback wait, on the bus a real-time run opens."""

    interface: str
    channel: str
    wire: bool
    """frames take bit time on a wire (``firmware_iface.bus.has_wire``)"""
    bitrate: int
    """bit/s the window is computed at"""
    bitrate_from: str
    """``"ip link"`` (a SocketCAN interface's own bit timing) or ``"config"`` (``[can]`` and the command line)"""
    least_us: float
    """µs, the CMD and every FB back to back without stuff bits"""
    most_us: float
    """µs, with worst-case stuffing behind one STATUS frame"""
    wait_us: float
    """µs, how long the loop waits after the SYNC for the FB frames"""
    warning: str | None
    """said on stderr and in the summary: feedback can be late on this bus (or would be on a wire)"""

    def to_json(self) -> dict[str, Any]:
        return {"interface": self.interface, "channel": self.channel, "wire": self.wire, "bitrate": self.bitrate,
                "bitrate_from": self.bitrate_from, "cycle_least_us": self.least_us, "cycle_most_us": self.most_us,
                "feedback_wait_us": self.wait_us, "warning": self.warning}


def check_bus_timing(cfg: Config, n_nodes: int, choice: BusChoice | None = None, interface: str | None = None,
                     channel: str | None = None) -> BusTiming:
    """ConfigError (exit 2, nothing opened) if the bus a run would open has a wire and one cycle's
    CMD and FB frames cannot be on it within the feedback wait, whatever their data: every cycle's
    feedback would come late and the loop would run on predictions until its feedback timeout.
    Where only the worst case does not fit on a wire (bit stuffing, a STATUS frame in the way), or
    the bus has no wire and the cycle would not fit on one, the result carries a warning."""
    bus = resolve_bus(cfg.can, interface, channel, choice)
    iface, chan, bitrate, fd, data_bitrate = bus.interface, str(bus.channel), bus.bitrate, bus.fd, bus.data_bitrate
    wire = has_wire(iface, chan)
    source, notes = "config", []
    real = socketcan_bit_rates(chan) if iface == "socketcan" and wire else None
    if real is not None:  # SocketCAN's bit timing is the interface's (`ip link`), not the config's
        source = "ip link"
        if real.bitrate != bitrate:
            notes.append(f"the config says {bitrate / 1e6:g} Mbit/s, {chan} runs at {real.bitrate / 1e6:g} Mbit/s "
                         "(ip link): checked at the interface's rate; set [can] bitrate to it")
            bitrate = real.bitrate
        if fd and not real.fd:
            notes.append(f"[can] fd is on but {chan} is not in FD mode (ip link ... fd on)")
        data_bitrate = real.data_bitrate or data_bitrate
    w = cycle_window(n_nodes, bitrate, fd, data_bitrate)
    wait = FEEDBACK_WAIT * cfg.control.period
    kind = f"CAN FD (data {data_bitrate / 1e6:g} Mbit/s)" if fd else "classic CAN"
    what = (f"one cycle's CMD and {n_nodes} FB frames take {w.least * 1e6:.0f}-{w.most * 1e6:.0f} µs on "
            f"{bitrate / 1e6:g} Mbit/s {kind} "
            f"(no stuffing - worst-case stuffing behind a STATUS frame), the feedback wait at [control] rate "
            f"{cfg.control.rate:g} Hz is {wait * 1e6:.0f} µs ({FEEDBACK_WAIT:g}·T)")
    if real is not None:
        fix = (f"lower [control] rate, or give {chan} a faster bit rate (ip link set {chan} type can bitrate ..., "
               "or dbitrate ... fd on with [can] fd = true) and [can] the same")
    else:
        fix = "lower [control] rate, raise [can] bitrate, or set [can] fd = true with a faster [can] data_bitrate"
        if iface == "socketcan":
            fix += " ([can] bitrate or --bitrate must say the rate `ip link` set on the interface)"
    warning = None
    if w.least > wait:
        if wire:
            raise ConfigError("; ".join([f"[control] rate: {what}: every cycle's feedback would come late"] + notes
                                        + [fix]))
        warning = (f"{what}: on a wire every cycle's feedback would come late ({iface} has no bit timing, so "
                   f"this run cannot show it); {fix}")
    elif w.most > wait and wire:
        warning = (f"{what}: some cycles' feedback can come late (they run on the prediction; the nodes' own "
                   "reply time comes on top)")
    if notes:
        warning = "; ".join(notes + ([warning] if warning else []))
    return BusTiming(iface, chan, wire, bitrate, source, w.least * 1e6, w.most * 1e6, wait * 1e6, warning)

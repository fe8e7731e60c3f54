"""Opening the bus from ``[can]``: any python-can interface, with errors that
say what to do (e.g. how to create vcan0)."""

from __future__ import annotations

import logging
from typing import Any

import can

from cableloop.config import CanSection
from cableloop.errors import CableloopError

__all__ = ["BusOpenError", "open_bus", "bus_kwargs", "VCAN_HELP"]

log = logging.getLogger(__name__)

VCAN_HELP = ("create it with: sudo modprobe vcan && sudo ip link add dev {ch} type vcan && "
             "sudo ip link set up {ch}; on a kernel without CAN (WSL2, containers) run the "
             "SocketCAN lane in a VM: scripts/vm_lane.sh")


class BusOpenError(CableloopError):
    exit_code = 2


def bus_kwargs(sec: CanSection, interface: str | None = None, channel: str | None = None) -> dict[str, Any]:
    iface = interface or sec.interface
    ch = channel or sec.channel
    kw: dict[str, Any] = {"interface": iface, "channel": ch}
    if iface == "socketcan":
        kw["fd"] = sec.fd
    elif iface == "udp_multicast":
        # Only ever inside a private network namespace (see README): the group must not leave the host.
        if ch == "cableloop":
            from can.interfaces.udp_multicast import UdpMulticastBus

            kw["channel"] = UdpMulticastBus.DEFAULT_GROUP_IPv4
        kw["fd"] = sec.fd
        kw["hop_limit"] = 0
    elif iface == "virtual":
        kw["receive_own_messages"] = False
    else:
        kw["bitrate"] = sec.bitrate
        if sec.fd:
            kw["fd"] = True
            kw["data_bitrate"] = sec.data_bitrate
    return kw


def open_bus(sec: CanSection, interface: str | None = None, channel: str | None = None) -> can.BusABC:
    """A python-can bus for ``[can]`` (overridable); raises BusOpenError with a remedy."""
    kw = bus_kwargs(sec, interface, channel)
    try:
        if kw["interface"] == "virtual":  # same channels as python-can's, without its per-frame deepcopy
            from firmware_iface.leanbus import LeanVirtualBus

            return LeanVirtualBus(channel=kw["channel"], receive_own_messages=kw["receive_own_messages"])
        return can.Bus(**kw)
    except (OSError, can.CanError, ImportError, ValueError) as e:
        ch = kw["channel"]
        if kw["interface"] == "socketcan":
            raise BusOpenError(f"can: cannot open SocketCAN interface {ch!r} ({e}); "
                               + VCAN_HELP.format(ch=ch)) from None
        if kw["interface"] == "udp_multicast":
            raise BusOpenError(f"can: cannot open udp_multicast group {ch!r} ({e}); it needs msgpack and a "
                               "multicast route: run inside a private namespace (unshare -n; ip link set lo up; "
                               "ip route add 224.0.0.0/4 dev lo)") from None
        raise BusOpenError(f"can: cannot open interface {kw['interface']!r} channel {ch!r}: {e}") from None

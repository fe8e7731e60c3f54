"""Opening the bus from ``[can]``: any python-can interface, with errors that
say what to do (e.g. how to create vcan0)."""

from __future__ import annotations

import logging
import time
from collections import deque
from typing import Any, Callable

import can

from cableloop.config import CanSection
from cableloop.errors import CableloopError

__all__ = ["BusOpenError", "open_bus", "bus_kwargs", "VCAN_HELP", "OwnEchoFilter"]

log = logging.getLogger(__name__)

VCAN_HELP = ("create it with: sudo modprobe vcan && sudo ip link add dev {ch} type vcan && "
             "sudo ip link set up {ch}; on a kernel without CAN (WSL2, containers) run the "
             "SocketCAN lane in a VM: scripts/vm_lane.sh")


class BusOpenError(CableloopError):
    exit_code = 2


def bus_kwargs(sec: CanSection, interface: str | None = None, channel: str | None = None,
               own_echoes: bool = False) -> dict[str, Any]:
    iface = interface or sec.interface
    ch = channel or sec.channel
    kw: dict[str, Any] = {"interface": iface, "channel": ch}
    if iface == "socketcan":
        kw["fd"] = sec.fd
        if own_echoes:
            kw["receive_own_messages"] = True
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


class OwnEchoFilter(can.BusABC):
    """``inner`` without the sender's own frames coming back: a CAN bus opened without
    ``receive_own_messages``. python-can's udp_multicast documents that option as off but
    the kernel loops every multicast datagram back to the sending socket too (needed: the
    other processes on this host receive through the same loopback), so each frame sent
    was also received: the controller's CAN log held every CMD twice and its bus load
    counted them twice (0.50 against 0.37 in the same run lockstep). A received frame equal
    in id and data to one sent and not yet seen back is that echo, dropped once; a frame
    from another sender that is byte-identical to one of ours still in flight is dropped
    with it (only a second sender on our own ids can send one).

    ``report_echoes``: each echo is handed to ``on_echo`` (set by its user, the bus master)
    before it is dropped: its kernel time stamp is when the frame went out. Matching bytes
    against what was sent is the only test that works everywhere: python-can's ``is_rx`` on
    SocketCAN is False for every frame sent from this host (MSG_DONTROUTE), a simulator's on
    vcan included, not only for this socket's own."""

    def __init__(self, inner: can.BusABC, window: int = 64, report_echoes: bool = False, **kwargs: Any) -> None:
        self.inner = inner
        self.report_echoes = report_echoes
        self.on_echo: Callable[[can.Message], None] | None = None
        self.echoes = 0  # own frames seen back and dropped
        self._pending: deque[tuple[int, bytes]] = deque(maxlen=window)  # sent, echo not yet seen
        self.channel_info = f"no-echo({inner.channel_info})"
        super().__init__(channel=getattr(inner, "channel", None), **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self._pending.append((msg.arbitration_id, bytes(msg.data)))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if end is None else max(0.0, end - time.monotonic())
            msg = self.inner.recv(left)
            if msg is None:
                return None, False
            key = (msg.arbitration_id, bytes(msg.data))
            if self._pending and key in self._pending:
                self._pending.remove(key)
                self.echoes += 1
                if self.on_echo is not None:
                    self.on_echo(msg)
                continue  # the next one, within what is left of the timeout
            return msg, False

    def set_filters(self, filters: Any = None) -> None:
        """Filters go to ``inner`` (on SocketCAN the kernel's); none are applied here."""
        self._filters = None
        self.inner.set_filters(filters)

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def open_bus(sec: CanSection, interface: str | None = None, channel: str | None = None,
             own_echoes: bool = False) -> can.BusABC:
    """A python-can bus for ``[can]`` (overridable); raises BusOpenError with a remedy.

    ``own_echoes``: the frames this bus sent come back (SocketCAN ``receive_own_messages``;
    udp_multicast's loopback always) and are reported to ``OwnEchoFilter.on_echo`` with the
    kernel's time stamp of when they went out, then dropped: the controller times its SYNCs
    by them. Interfaces without echoes (the in-process virtual bus) report none; the caller
    falls back to its clock."""
    kw = bus_kwargs(sec, interface, channel, own_echoes)
    try:
        if kw["interface"] == "virtual":  # same channels as python-can's, without its per-frame deepcopy
            from cableloop.firmware_iface.leanbus import LeanVirtualBus

            return LeanVirtualBus(channel=kw["channel"], receive_own_messages=kw["receive_own_messages"])
        if kw["interface"] == "udp_multicast" or (own_echoes and kw["interface"] == "socketcan"):
            return OwnEchoFilter(can.Bus(**kw), report_echoes=own_echoes)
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

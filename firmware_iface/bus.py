"""Opening the bus from ``[can]``: any python-can interface, with errors that
say what to do (e.g. how to create vcan0)."""

from __future__ import annotations

import json
import logging
import subprocess
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import can

from cableloop.config import CanSection
from cableloop.errors import CableloopError

__all__ = ["BusOpenError", "BusChoice", "Link", "EchoSource", "open_link", "open_bus", "bus_kwargs", "VCAN_HELP",
           "OwnEchoFilter", "has_wire", "SYSFS_NET", "BitRates", "socketcan_bit_rates", "ResolvedBus", "resolve_bus"]

log = logging.getLogger(__name__)

VCAN_HELP = ("create it with: sudo modprobe vcan && sudo ip link add dev {ch} type vcan && "
             "sudo ip link set up {ch}; on a kernel without CAN (WSL2, containers) run the "
             "SocketCAN lane in a VM: scripts/vm_lane.sh")


class BusOpenError(CableloopError):
    exit_code = 2


SYSFS_NET = Path("/sys/class/net")
"""where the kernel lists its network interfaces (a virtual one resolves under ``/sys/devices/virtual``)"""


def has_wire(interface: str, channel: str, sysfs: Path = SYSFS_NET) -> bool:
    """Whether frames on this bus take bit time on a wire: not python-can's ``virtual`` or
    ``udp_multicast``, nor a SocketCAN interface the kernel lists as virtual (vcan, vxcan). A
    SocketCAN channel the kernel does not list counts as a wire (its timing is checked before the
    bus is opened, and that open then fails on its own)."""
    if interface in ("virtual", "udp_multicast"):
        return False
    if interface == "socketcan":
        link = sysfs / channel
        if link.exists():
            return "/devices/virtual/" not in str(link.resolve())
    return True


@dataclass(frozen=True)
class BitRates:
    """The bit timing a CAN interface runs at (as its driver reports it)."""

    bitrate: int
    """bit/s, the nominal (arbitration) rate"""
    fd: bool
    """CAN FD mode is on"""
    data_bitrate: int | None
    """bit/s of the FD data phase (None: not reported)"""


def socketcan_bit_rates(channel: str, run: Callable[..., Any] = subprocess.run) -> BitRates | None:
    """The bit rates the kernel's CAN driver set on ``channel`` (``ip -details -json link show``:
    ``linkinfo.info_data.bittiming``), or None where it reports none: vcan, an interface that is
    not there, no ``ip``, output it does not know."""
    try:
        r = run(["ip", "-details", "-json", "link", "show", "dev", channel], capture_output=True, text=True,
                timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if r.returncode != 0:
        return None
    try:
        info = json.loads(r.stdout)[0]["linkinfo"]
        if info.get("info_kind") != "can":
            return None
        data = info.get("info_data") or {}
        bitrate = data["bittiming"]["bitrate"]
        data_bitrate = (data.get("data_bittiming") or {}).get("bitrate")
        fd = "FD" in (data.get("ctrlmode") or [])
    except (ValueError, LookupError, TypeError, AttributeError):
        return None
    if not isinstance(bitrate, int) or bitrate <= 0:
        return None
    return BitRates(bitrate, fd, data_bitrate if isinstance(data_bitrate, int) and data_bitrate > 0 else None)


@dataclass(frozen=True)
class BusChoice:
    """Which bus to open: the command line over ``[can]`` over python-can's own configuration
    (``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE``, ``~/.canrc``), else the in-process
    ``virtual`` bus. ``options``: adapter keyword arguments passed through to ``can.Bus``
    (e.g. PCAN ``device_id``, Kvaser ``serial``, slcan ``tty_baudrate``, gs_usb ``index``)."""

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    fd: bool | None = None
    data_bitrate: int | None = None
    options: Mapping[str, Any] = field(default_factory=dict)


def _python_can_config() -> dict[str, Any]:
    """python-can's configuration (environment, ``~/.canrc``, ``/etc/can.conf``): what it names."""
    from can.util import load_config

    try:
        found = load_config()
    except (can.CanInterfaceNotImplementedError, ValueError):
        return {}
    return {k: v for k, v in found.items() if v is not None}


@dataclass(frozen=True)
class ResolvedBus:
    """The bus a ``[can]`` section and the command line name: interface, channel and bit timing."""

    interface: str
    channel: Any
    """as named (python-can's configuration may give an adapter's channel as a number)"""
    bitrate: int
    """bit/s (on SocketCAN what the config says: the interface's own is set by ``ip link``)"""
    fd: bool
    data_bitrate: int


def resolve_bus(sec: CanSection, interface: str | None = None, channel: str | None = None,
                choice: BusChoice | None = None, use_python_can_config: bool = True) -> ResolvedBus:
    """The explicit ``interface``/``channel`` over the command line's ``choice`` over ``[can]`` over
    python-can's own configuration, else the in-process ``virtual`` bus."""
    ch_ = choice or BusChoice()
    iface = interface or ch_.interface or sec.interface
    ch = channel or ch_.channel or (sec.channel if sec.interface is None or iface == sec.interface else None)
    extra: dict[str, Any] = {}
    if iface is None and use_python_can_config:
        extra = _python_can_config()
        iface = extra.pop("interface", None)
        ch = ch or extra.pop("channel", None)
    iface = iface or "virtual"
    ch = ch or "cableloop"
    if iface == "udp_multicast" and ch == "cableloop":
        from can.interfaces.udp_multicast import UdpMulticastBus

        ch = UdpMulticastBus.DEFAULT_GROUP_IPv4
    return ResolvedBus(iface, ch, int(ch_.bitrate or extra.get("bitrate") or sec.bitrate),
                       bool(sec.fd if ch_.fd is None else ch_.fd),
                       int(ch_.data_bitrate or extra.get("data_bitrate") or sec.data_bitrate))


def bus_kwargs(sec: CanSection, interface: str | None = None, channel: str | None = None,
               own_echoes: bool = False, choice: BusChoice | None = None,
               use_python_can_config: bool = True) -> dict[str, Any]:
    """``can.Bus`` keyword arguments for ``[can]`` with the command line's ``choice`` over it
    (:func:`resolve_bus`)."""
    r = resolve_bus(sec, interface, channel, choice, use_python_can_config)
    kw: dict[str, Any] = {"interface": r.interface, "channel": r.channel}
    if r.interface == "socketcan":
        kw["fd"] = r.fd
        if own_echoes:
            kw["receive_own_messages"] = True
    elif r.interface == "udp_multicast":
        # Only ever inside a private network namespace (docs/hil.md): the group must not leave the host.
        kw["fd"] = r.fd
        kw["hop_limit"] = 0
    elif r.interface == "virtual":
        kw["receive_own_messages"] = False
    else:
        kw["bitrate"] = r.bitrate
        if r.fd:
            kw["fd"] = True
            kw["data_bitrate"] = r.data_bitrate
    kw.update((choice or BusChoice()).options)
    return kw


class EchoSource(Protocol):
    """A bus that reports the frames its owner sent as they come back, with their time stamps."""

    def subscribe(self, fn: Callable[[can.Message], None]) -> None:
        """Call ``fn(msg)`` for each of our own frames seen back (before it is dropped)."""
        ...


@dataclass(frozen=True)
class Link:
    """An opened bus and what its user may rely on."""

    bus: can.BusABC
    echoes: EchoSource | None = None
    """reports our own frames back with the bus's time stamp (None: this bus gives none)"""
    kernel_filters: bool = False
    """``set_filters`` reaches the kernel (SocketCAN): error frames still arrive"""
    fd: bool = False
    """frames go out as CAN FD"""
    interface: str = ""
    """the python-can interface opened"""
    channel: str = ""
    """its channel"""


class OwnEchoFilter(can.BusABC):
    """``inner`` without the sender's own frames coming back: a CAN bus opened without
    ``receive_own_messages``. python-can's udp_multicast documents that option as off but
    the kernel loops every multicast datagram back to the sending socket too (needed: the
    other processes on this host receive through the same loopback), so each frame sent
    would also be received (logged twice, counted twice in the bus load). A received frame equal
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
        super().__init__(channel=getattr(inner, "channel", None) or "", **kwargs)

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

    def subscribe(self, fn: Callable[[can.Message], None]) -> None:
        """:class:`EchoSource`: ``fn`` gets each echo before it is dropped."""
        self.on_echo = fn

    def set_filters(self, filters: Any = None) -> None:
        """Filters go to ``inner`` (on SocketCAN the kernel's); none are applied here."""
        self._filters = None
        self.inner.set_filters(filters)

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def open_link(sec: CanSection, interface: str | None = None, channel: str | None = None,
              own_echoes: bool = False, choice: BusChoice | None = None,
              use_python_can_config: bool = True) -> Link:
    """The bus of ``[can]`` (the command line's ``choice`` over it) as a :class:`Link`;
    raises BusOpenError with a remedy.

    ``own_echoes``: the frames this bus sent come back (SocketCAN ``receive_own_messages``;
    udp_multicast's loopback always) and are reported through ``Link.echoes`` with the
    kernel's time stamp of when they went out, then dropped: the controller times its SYNCs
    by them. Interfaces without echoes (the in-process virtual bus) report none; the caller
    falls back to its clock."""
    kw = bus_kwargs(sec, interface, channel, own_echoes, choice, use_python_can_config)
    fd = bool(sec.fd if choice is None or choice.fd is None else choice.fd)
    try:
        if kw["interface"] == "virtual":  # same channels as python-can's, without its per-frame deepcopy
            from cableloop.firmware_iface.leanbus import LeanVirtualBus

            opts = {k: v for k, v in kw.items() if k not in ("interface", "channel", "receive_own_messages")}
            return Link(LeanVirtualBus(channel=kw["channel"], receive_own_messages=kw["receive_own_messages"],
                                       **opts), fd=fd, interface="virtual", channel=str(kw["channel"]))
        socketcan = kw["interface"] == "socketcan"
        if kw["interface"] == "udp_multicast" or (own_echoes and socketcan):
            f = OwnEchoFilter(can.Bus(**kw), report_echoes=own_echoes)
            return Link(f, echoes=f if own_echoes else None, kernel_filters=socketcan, fd=fd,
                        interface=kw["interface"], channel=str(kw["channel"]))
        return Link(can.Bus(**kw), kernel_filters=socketcan, fd=fd, interface=kw["interface"],
                    channel=str(kw["channel"]))
    except (OSError, can.CanError, ImportError, ValueError, TypeError) as e:
        ch = kw["channel"]
        if kw["interface"] == "socketcan":
            raise BusOpenError(f"can: cannot open SocketCAN interface {ch!r} ({e}); "
                               + VCAN_HELP.format(ch=ch)) from None
        if kw["interface"] == "udp_multicast":
            raise BusOpenError(f"can: cannot open udp_multicast group {ch!r} ({e}); it needs msgpack and a "
                               "multicast route: run inside a private namespace (unshare -n; ip link set lo up; "
                               "ip route add 224.0.0.0/4 dev lo)") from None
        raise BusOpenError(f"can: cannot open interface {kw['interface']!r} channel {ch!r}: {e}") from None


def open_bus(sec: CanSection, interface: str | None = None, channel: str | None = None,
             own_echoes: bool = False, choice: BusChoice | None = None) -> can.BusABC:
    """The bus alone of :func:`open_link`."""
    return open_link(sec, interface, channel, own_echoes, choice).bus

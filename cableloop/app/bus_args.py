"""The bus options of every command that opens one (python-can's names and meanings)."""

from __future__ import annotations

import argparse

from cableloop.errors import ConfigError
from cableloop.firmware_iface.bus import BusChoice

__all__ = ["add_bus_args", "bus_choice"]


def add_bus_args(p: argparse.ArgumentParser, can_option: bool = False) -> None:
    """``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``, ``--fd``, ``--data-bitrate``,
    ``--bus-kwargs`` as python-can's own tools have them (``can.logger``, ``can.viewer``);
    ``can_option``: also ``--can INTERFACE[:CHANNEL]`` (the same in one word)."""
    g = p.add_argument_group("bus (python-can; default: [can], then CAN_INTERFACE/CAN_CHANNEL/CAN_BITRATE "
                             "or ~/.canrc, then the in-process virtual bus)")
    if can_option:
        g.add_argument("--can", default=None, metavar="INTERFACE[:CHANNEL]",
                       help="python-can bus, e.g. socketcan:vcan0 or udp_multicast")
    g.add_argument("-i", "--interface", default=None, help="python-can interface, e.g. socketcan, pcan, kvaser")
    g.add_argument("-c", "--channel", default=None, help="channel, e.g. can0, vcan0, PCAN_USBBUS1")
    g.add_argument("-b", "--bitrate", type=int, default=None, help="bit/s (arbitration phase)")
    g.add_argument("--fd", action=argparse.BooleanOptionalAction, default=None, help="CAN FD frames")
    g.add_argument("--data-bitrate", type=int, default=None, help="bit/s of the CAN FD data phase")
    g.add_argument("--bus-kwargs", nargs="+", default=None, metavar="KEY=VALUE",
                   help="adapter options passed to can.Bus, e.g. device_id=1 (PCAN), serial=12345 (Kvaser), "
                        "tty_baudrate=115200 (slcan), index=0 (gs_usb)")


def bus_choice(args: argparse.Namespace) -> BusChoice:
    """The options as a :class:`BusChoice`; ConfigError (exit 2) naming a bad one."""
    import can
    from can.util import cast_from_string

    iface, channel = getattr(args, "interface", None), getattr(args, "channel", None)
    text = getattr(args, "can", None)
    if text:
        if iface or channel:
            raise ConfigError("--can: give either --can or --interface/--channel, not both")
        iface, _, ch = text.partition(":")
        channel = ch or None
    if iface is not None and iface not in can.VALID_INTERFACES:
        raise ConfigError(f"--interface: unknown python-can interface {iface!r} "
                          f"(expected one of {sorted(can.VALID_INTERFACES)})")
    for name in ("bitrate", "data_bitrate"):
        v = getattr(args, name, None)
        if v is not None and not 0 < v <= 20_000_000:
            raise ConfigError(f"--{name.replace('_', '-')}: expected bit/s in (0, 20e6], got {v}")
    options: dict[str, object] = {}
    for item in getattr(args, "bus_kwargs", None) or ():
        key, eq, val = item.partition("=")
        if not eq or not key.isidentifier():
            raise ConfigError(f"--bus-kwargs: expected KEY=VALUE, got {item!r}")
        if key in ("interface", "channel", "bitrate", "fd", "data_bitrate"):
            raise ConfigError(f"--bus-kwargs: {key} has its own option (--{key.replace('_', '-')})")
        options[key] = cast_from_string(val)
    return BusChoice(iface, channel, getattr(args, "bitrate", None), getattr(args, "fd", None),
                     getattr(args, "data_bitrate", None), options)

"""The C node logic (``c/cl_node.[ch]``) behind :class:`~cableloop.firmware_iface.node.NodeLogic`'s
interface, through ctypes: the simulator's virtual nodes run the firmware's own code.

Times are handed to C as integer microseconds (``round(now·1e6)``), as a port's clock gives them.
The ctypes mirror of ``cl_node_t`` is checked against the library's ``cl_node_layout`` on load.
"""

from __future__ import annotations

import ctypes
import functools

import can

from cableloop.firmware_iface.cbuild import build_node_library
from cableloop.firmware_iface.codec import REJECT_REASONS, FrameError, RejectCounter
from cableloop.firmware_iface.frames import Frame
from cableloop.firmware_iface.node import NodeParams, to_micros
from cableloop.firmware_iface.states import SAFE_STATES, Fault, Mode, State

__all__ = ["CNodeLogic", "CNodeBank", "library", "CFrame"]

FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR, FLAG_FD = 0x01, 0x02, 0x04, 0x08


class _Counter(ctypes.Structure):
    _fields_ = [("last", ctypes.c_uint8), ("has_last", ctypes.c_uint8), ("rejected_in_row", ctypes.c_uint8),
                ("resync_after", ctypes.c_uint8)]


class _Config(ctypes.Structure):
    _fields_ = [("node", ctypes.c_uint8), ("command_timeout_us", ctypes.c_uint32),
                ("status_period_us", ctypes.c_uint32), ("safe_decel", ctypes.c_double),
                ("safe_ramp", ctypes.c_double)]


class _Node(ctypes.Structure):
    _fields_ = [("cfg", _Config), ("state", ctypes.c_uint8), ("fault", ctypes.c_uint8), ("mode", ctypes.c_uint8),
                ("sync_counter", ctypes.c_uint8), ("status_counter", ctypes.c_uint8),
                ("state_changed", ctypes.c_uint8), ("has_last_cmd", ctypes.c_uint8),
                ("has_last_status", ctypes.c_uint8), ("force_setpoint", ctypes.c_double),
                ("last_cmd_us", ctypes.c_uint64), ("last_status_us", ctypes.c_uint64),
                ("e2e_rejects", ctypes.c_uint32), ("rejects", ctypes.c_uint32 * len(REJECT_REASONS)),
                ("cmd_counter", _Counter), ("ctrl_counter", _Counter)]


class CFrame(ctypes.Structure):
    """``cl_frame_t``: one CAN (FD) frame."""

    _fields_ = [("id", ctypes.c_uint32), ("len", ctypes.c_uint8), ("flags", ctypes.c_uint8),
                ("data", ctypes.c_uint8 * 64)]


_LAYOUT_FIELDS = ("cfg", "state", "fault", "mode", "sync_counter", "status_counter", "state_changed",
                  "has_last_cmd", "has_last_status", "force_setpoint", "last_cmd_us", "last_status_us",
                  "e2e_rejects", "rejects", "cmd_counter", "ctrl_counter")


@functools.cache
def library() -> ctypes.CDLL:
    """The built library with its signatures set and its layout checked (BuildError if no compiler)."""
    lib = ctypes.CDLL(str(build_node_library()))
    P, F = ctypes.POINTER(_Node), ctypes.POINTER(CFrame)
    u64, dbl = ctypes.c_uint64, ctypes.c_double
    sigs = {"cl_node_init": (ctypes.c_int, [P, ctypes.POINTER(_Config)]), "cl_node_boot": (None, [P]),
            "cl_node_raise_fault": (None, [P, ctypes.c_int]), "cl_node_on_frame": (ctypes.c_bool, [P, F, u64]),
            "cl_node_tick": (None, [P, u64]), "cl_node_feedback": (ctypes.c_int, [P, dbl, dbl, F]),
            "cl_node_status_due": (ctypes.c_bool, [P, u64]),
            "cl_node_status": (ctypes.c_int, [P, u64, dbl, dbl, F]),
            "cl_node_layout": (ctypes.c_size_t, [ctypes.POINTER(ctypes.c_uint32), ctypes.c_size_t]),
            "cl_bank_on_frame": (ctypes.c_uint32, [P, ctypes.c_size_t, ctypes.c_uint32, ctypes.c_uint8,
                                                   ctypes.c_char_p, ctypes.c_uint8, u64]),
            "cl_bank_tick": (None, [P, ctypes.c_size_t, u64]),
            "cl_bank_status_due": (ctypes.c_uint32, [P, ctypes.c_size_t, u64])}
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    out = (ctypes.c_uint32 * 32)()
    k = lib.cl_node_layout(out, 32)
    want = [ctypes.sizeof(_Node), *(getattr(_Node, f).offset for f in _LAYOUT_FIELDS), ctypes.sizeof(CFrame)]
    if list(out[:k]) != want:
        raise RuntimeError(f"cl_node_t layout {list(out[:k])} does not match the binding's {want}")
    return lib


class CNodeLogic:
    """One node whose protocol logic is the C ``cl_node_t`` (same interface as ``NodeLogic``)."""

    def __init__(self, node: int, command_timeout: float = 0.050, status_period: float = 0.050,
                 safe_decel: float = 12.0, safe_ramp: float = 0.05, *, storage: _Node | None = None) -> None:
        """``storage``: the ``cl_node_t`` to use (an element of a :class:`CNodeBank`'s array); default its own."""
        self._lib = lib = library()
        self.node, self.command_timeout, self.status_period = node, command_timeout, status_period
        self.safe_decel, self.safe_ramp = safe_decel, safe_ramp
        self._n = _Node() if storage is None else storage
        cfg = _Config(node, to_micros(command_timeout), to_micros(status_period), safe_decel, safe_ramp)
        if lib.cl_node_init(ctypes.byref(self._n), ctypes.byref(cfg)) != 0:
            raise ValueError(f"cl_node_init refused node={node}, command_timeout={command_timeout}, "
                             f"safe_decel={safe_decel}, safe_ramp={safe_ramp}")
        self._ref = ctypes.byref(self._n)
        self._in, self._out = CFrame(), CFrame()
        self._in_ref, self._out_ref = ctypes.byref(self._in), ctypes.byref(self._out)
        self._on_frame, self._tick, self._due = lib.cl_node_on_frame, lib.cl_node_tick, lib.cl_node_status_due

    # ---------------------------------------------------------------- state
    @property
    def state(self) -> State:
        return State(self._n.state)

    @property
    def fault(self) -> Fault:
        return Fault(self._n.fault)

    @property
    def mode(self) -> Mode:
        return Mode(self._n.mode)

    @property
    def force_setpoint(self) -> float:
        return float(self._n.force_setpoint)

    @property
    def e2e_rejects(self) -> int:
        return int(self._n.e2e_rejects)

    @property
    def rejects(self) -> RejectCounter:
        """Rejected frames by reason (a copy)."""
        r = RejectCounter()
        for name, k in zip(REJECT_REASONS, self._n.rejects):
            if k:
                r[name] = int(k)
        return r

    @property
    def last_valid_cmd(self) -> float | None:
        return self._n.last_cmd_us * 1e-6 if self._n.has_last_cmd else None

    @property
    def applies_force(self) -> bool:
        n = self._n
        return n.state == 2 and n.mode == 1  # ENABLED, FORCE (cl_node_applies_force)

    @property
    def in_safe_state(self) -> bool:
        return self.state in SAFE_STATES or self.mode is not Mode.FORCE

    # --------------------------------------------------------------- events
    def boot(self) -> None:
        self._lib.cl_node_boot(self._ref)

    def raise_fault(self, fault: Fault) -> None:
        self._lib.cl_node_raise_fault(self._ref, int(fault))

    def on_frame(self, msg: can.Message, now: float, parsed: Frame | FrameError | None = None) -> bool:
        """Handle one received frame (``parsed`` is ignored: the C logic parses for itself)."""
        f = self._in
        data = msg.data
        n = len(data)
        if n > 64:
            n = 64
            data = data[:64]
        f.id = msg.arbitration_id
        f.len = n
        f.flags = _flags(msg)
        if n:
            ctypes.memmove(f.data, bytes(data), n)
        return bool(self._on_frame(self._ref, self._in_ref, to_micros(now)))

    def tick(self, now: float) -> None:
        self._tick(self._ref, to_micros(now))

    # -------------------------------------------------------------- outputs
    def _frame_out(self) -> can.Message:
        o = self._out
        return can.Message(arbitration_id=o.id, is_extended_id=False, data=bytes(o.data[:o.len]))

    def feedback(self, position: float, deflection: float) -> can.Message:
        if self._lib.cl_node_feedback(self._ref, position, deflection, self._out_ref) != 0:
            raise ValueError(f"FB{self.node}: position {position!r} or deflection {deflection!r} outside the DBC range")
        return self._frame_out()

    def status_due(self, now: float) -> bool:
        return bool(self._due(self._ref, to_micros(now)))

    def status(self, now: float, force: float, velocity: float) -> can.Message:
        if self._lib.cl_node_status(self._ref, to_micros(now), force, velocity, self._out_ref) != 0:
            raise ValueError(f"STATUS{self.node}: force {force!r} or velocity {velocity!r} outside the DBC range")
        return self._frame_out()


def _flags(msg: can.Message) -> int:
    return ((FLAG_EXTENDED if msg.is_extended_id else 0) | (FLAG_REMOTE if msg.is_remote_frame else 0)
            | (FLAG_ERROR if msg.is_error_frame else 0) | (FLAG_FD if msg.is_fd else 0))


class CNodeBank:
    """The simulator's nodes as one ``cl_node_t`` array: one C call per frame for all of them
    (``cl_bank_on_frame``, ``cl_bank_tick``, ``cl_bank_status_due``); ``nodes[i]`` is a
    :class:`CNodeLogic` on element i, for what is per node (FB, STATUS, local faults)."""

    impl = "c"
    needs_parse = False  # the C logic parses for itself

    def __init__(self, node_ids: list[int], params: NodeParams) -> None:
        self._lib = lib = library()
        self._params = params
        self._array = (_Node * len(node_ids))()
        self._count = len(node_ids)
        self._bits = [1 << k for k in range(self._count)]
        self.nodes = [self._node(i, k) for k, i in enumerate(node_ids)]
        # The per-frame calls go through untyped function pointers with their pointer and count
        # prebuilt (a typed ctypes call converts every argument: three times the cost).
        self._c_ptr, self._c_count = ctypes.c_void_p(ctypes.addressof(self._array)), ctypes.c_size_t(self._count)
        self._bank_frame, self._bank_due = lib["cl_bank_on_frame"], lib["cl_bank_status_due"]
        self._bank_tick = lib["cl_bank_tick"]
        self._bank_frame.restype = self._bank_due.restype = ctypes.c_uint32
        self._bank_tick.restype = None

    def _node(self, node: int, k: int) -> CNodeLogic:
        p = self._params
        return CNodeLogic(node, p.command_timeout, p.status_period, p.safe_decel, p.safe_ramp, storage=self._array[k])

    def boot(self) -> None:
        for n in self.nodes:
            n.boot()

    def reboot(self, k: int) -> None:
        """Node k's logic starts afresh (BOOT, self-test, READY): its element is initialised again."""
        self.nodes[k] = self._node(self.nodes[k].node, k)
        self.nodes[k].boot()

    def on_frame(self, msg: can.Message, now: float, parsed: object = None) -> list[bool]:
        data = msg.data
        plain = not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd)
        mask = self._bank_frame(self._c_ptr, self._c_count, ctypes.c_uint32(msg.arbitration_id),
                                0 if plain else _flags(msg), bytes(data), len(data) if len(data) <= 64 else 64,
                                ctypes.c_uint64(to_micros(now)))
        return [mask & b != 0 for b in self._bits]

    def tick(self, now: float) -> None:
        self._bank_tick(self._c_ptr, self._c_count, ctypes.c_uint64(to_micros(now)))

    def status_due(self, now: float) -> list[bool]:
        mask = self._bank_due(self._c_ptr, self._c_count, ctypes.c_uint64(to_micros(now)))
        return [mask & b != 0 for b in self._bits]

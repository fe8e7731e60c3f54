"""A simulator's virtual nodes as one bank, in either implementation of the node logic.

``python``: :class:`~cableloop.firmware_iface.node.NodeLogic` objects; ``c``: the firmware's
``c/cl_node.c`` (:class:`~cableloop.firmware_iface.cnode.CNodeBank`, one C call per frame for
all nodes). Both answer the same calls; ``nodes[i]`` is node i for what is per node.
"""

from __future__ import annotations

from typing import Any, Protocol

import can

from cableloop.firmware_iface.node import NodeLogic, NodeParams

__all__ = ["NODE_IMPLS", "NodeParams", "NodeBank", "PyNodeBank", "make_bank"]

NODE_IMPLS = ("python", "c")


class NodeBank(Protocol):
    impl: str
    needs_parse: bool
    """on_frame wants ``frames.parse(msg)`` (one parse for every node) as ``parsed``"""
    nodes: list[Any]

    def boot(self) -> None: ...

    def reboot(self, k: int) -> None: ...

    def on_frame(self, msg: can.Message, now: float, parsed: object = None) -> list[bool]: ...

    def tick(self, now: float) -> None: ...

    def status_due(self, now: float) -> list[bool]: ...


class PyNodeBank:
    """Nodes running :class:`NodeLogic`; ``parsed`` (one ``frames.parse`` for all) is passed on."""

    impl = "python"
    needs_parse = True

    def __init__(self, node_ids: list[int], params: NodeParams) -> None:
        self._params = params
        self.nodes: list[NodeLogic] = [params.node(i) for i in node_ids]

    def boot(self) -> None:
        for n in self.nodes:
            n.boot()

    def reboot(self, k: int) -> None:
        self.nodes[k] = self._params.node(self.nodes[k].node)
        self.nodes[k].boot()

    def on_frame(self, msg: can.Message, now: float, parsed: object = None) -> list[bool]:
        return [n.on_frame(msg, now, parsed) for n in self.nodes]  # type: ignore[arg-type]

    def tick(self, now: float) -> None:
        for n in self.nodes:
            n.tick(now)

    def status_due(self, now: float) -> list[bool]:
        return [n.status_due(now) for n in self.nodes]


def make_bank(impl: str, node_ids: list[int], *, command_timeout: float, status_period: float,
              safe_decel: float, safe_ramp: float) -> NodeBank:
    """The nodes ``node_ids`` in implementation ``impl`` (one of NODE_IMPLS). The C logic is built on
    first use (``cbuild.BuildError``, exit 2, naming the compiler looked for, if there is none)."""
    params = NodeParams(command_timeout, status_period, safe_decel, safe_ramp)
    if impl == "python":
        return PyNodeBank(node_ids, params)
    if impl == "c":
        from cableloop.firmware_iface.cnode import CNodeBank

        return CNodeBank(node_ids, params)
    raise ValueError(f"node_impl: expected one of {NODE_IMPLS}, got {impl!r}")

"""The CAN protocol: DBC, codecs (Python and C), E2E, node state machine and logic, bus master, tools."""

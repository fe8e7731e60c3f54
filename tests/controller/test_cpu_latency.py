"""``[control] cpu_dma_latency``: the PM QoS request is written, held while open, withdrawn on release."""

import os
import struct

import pytest

from cableloop.controller.timing import CPU_DMA_LATENCY, hold_cpu_latency


def _open(fd):
    try:
        os.fstat(fd)
        return True
    except OSError:
        return False


def test_unset_takes_no_hold():
    h = hold_cpu_latency(None)
    assert h.fd is None and "unset" in h.message
    h.release()


def test_writes_the_value_as_s32_and_holds_the_file_open(tmp_path):
    f = tmp_path / "cpu_dma_latency"
    f.write_bytes(b"")
    h = hold_cpu_latency(25, path=str(f))
    assert h.fd is not None and _open(h.fd)
    assert f.read_bytes() == struct.pack("i", 25)  # what the kernel's PM QoS file expects
    assert "25 µs" in h.message
    fd = h.fd
    h.release()
    assert h.fd is None and not _open(fd)
    h.release()  # twice is harmless


def test_missing_interface_is_reported_not_raised(tmp_path):
    h = hold_cpu_latency(0, path=str(tmp_path / "absent" / "cpu_dma_latency"))
    assert h.fd is None
    assert "not available" in h.message and "absent" in h.message


def _kernel_request():
    fd = os.open(CPU_DMA_LATENCY, os.O_RDONLY)
    try:
        return struct.unpack("i", os.read(fd, 4))[0]
    finally:
        os.close(fd)


@pytest.mark.skipif(not os.access(CPU_DMA_LATENCY, os.R_OK | os.W_OK), reason="needs root: /dev/cpu_dma_latency")
def test_kernel_applies_the_request_while_held():
    """The kernel's aggregate request (read back from the device) is ours while held, and
    returns to what it was after release."""
    before = _kernel_request()
    h = hold_cpu_latency(0)
    try:
        assert h.fd is not None, h.message
        assert _kernel_request() == 0
    finally:
        h.release()
    assert _kernel_request() == before

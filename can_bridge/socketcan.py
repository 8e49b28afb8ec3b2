"""What python-can's SocketCAN bus does not tell: the frames the kernel dropped
because the socket's receive buffer was full, and that buffer's size.

A SocketCAN socket queues received frames in its receive buffer (Linux's
default `net.core.rmem_default`, 212,992 bytes, holds about 280 CAN frames:
each costs ~770 bytes of buffer).  When a reader falls behind by more than
that, the kernel drops the newest frames without any error to the reader;
it only counts them (`sk_drops`, read with `getsockopt(SO_MEMINFO)`).  A node
that needs to know what it lost reads that count (`rx_drops`); a node that
must ride out long stalls enlarges the buffer (`set_receive_buffer`).

Both take any bus a node is given (a `RecordingBus` or `FaultyBus` around a
`SocketcanBus` too) and return None for a bus without a SocketCAN socket.
"""
from __future__ import annotations

import socket
import struct

#: <linux/socket.h>, <linux/sock_diag.h>: SO_MEMINFO gives u32 sk_meminfo[SK_MEMINFO_VARS]
SO_MEMINFO = getattr(socket, "SO_MEMINFO", 55)
SK_MEMINFO_DROPS = 8
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)


def raw_socket(bus) -> socket.socket | None:
    """The AF_CAN socket under `bus` (through the wrappers that keep the real bus as `_bus`)."""
    seen = 0
    while bus is not None and seen < 8:
        sock = getattr(bus, "socket", None)
        if isinstance(sock, socket.socket) and sock.family == getattr(socket, "AF_CAN", -1):
            return sock
        bus = getattr(bus, "_bus", None)
        seen += 1
    return None


def rx_drops(bus) -> int | None:
    """Frames the kernel dropped for this socket since it was opened (receive buffer full)."""
    sock = raw_socket(bus)
    if sock is None:
        return None
    try:
        info = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * (SK_MEMINFO_DROPS + 1))
    except OSError:  # a kernel before 4.12
        return None
    if len(info) < 4 * (SK_MEMINFO_DROPS + 1):
        return None
    return struct.unpack_from("=I", info, 4 * SK_MEMINFO_DROPS)[0]


def receive_buffer(bus) -> int | None:
    """The socket's receive buffer [bytes] as the kernel accounts it (twice what was asked)."""
    sock = raw_socket(bus)
    return None if sock is None else sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def set_receive_buffer(bus, nbytes: int) -> int | None:
    """Ask for a receive buffer of `nbytes`: beyond `net.core.rmem_max` with CAP_NET_ADMIN
    (SO_RCVBUFFORCE), else up to rmem_max (SO_RCVBUF).  Returns the size the kernel
    granted (`receive_buffer`), None for a bus without a SocketCAN socket."""
    sock = raw_socket(bus)
    if sock is None:
        return None
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, int(nbytes))
    except PermissionError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(nbytes))
    return receive_buffer(bus)

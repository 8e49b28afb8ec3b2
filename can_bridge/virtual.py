"""python-can's in-process `virtual` interface, with a cheaper frame copy.

`VirtualBus.send` (python-can 4.x) hands every receiver a `copy.deepcopy` of
the message, most of its cost per frame (`clutch-ilc bench`, lockstep_ticks_per_s,
compares the two).  `FastVirtualBus` is the same class with `send` copying the
frame's fields directly (the payload is copied as `bytearray`, so no receiver
shares a buffer with the sender).  It joins the same channels as every plain
`can.Bus(interface="virtual")` in the process (python-can's own channel
registry), so nodes on either kind see each other's frames unchanged.
"""
from __future__ import annotations

import queue
import time

import can
from can.interfaces.virtual import VirtualBus


class FastVirtualBus(VirtualBus):
    """`can.interfaces.virtual.VirtualBus` with a copy that avoids `copy.deepcopy`."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            copy = can.Message(
                timestamp=timestamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                channel=self.channel_id, dlc=msg.dlc, data=bytearray(msg.data), is_fd=msg.is_fd,
                is_rx=bus_queue is not self.queue, bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator, check=False)
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")

"""python-can interface ``drsc_inproc``: an in-process bus that hands each frame on without a deep copy.

    can.Bus(interface="drsc_inproc", channel="rig-1")      # or: drsc hil run path1 -i drsc_inproc
    python -m can.logger -i drsc_inproc ...                 # (in-process only, like python-can's virtual)

The same contract as python-can's ``virtual`` interface (every bus opened on
the same channel in this process receives what the others send, in send
order; own frames only with ``receive_own_messages``; the timestamp is
``time.time()`` at send unless ``preserve_timestamps``; ``is_rx`` and
``channel`` set per receiver; no bitrate, no arbitration, no loss), at a
fraction of the cost per frame:

* each receiver gets its own ``can.Message`` with its own copy of the data,
  built by the constructor from the sent one (about 1.5 us), where
  ``virtual`` deep-copies it once per receiver (about 15 us here); a
  receiver may modify what it got (hil.bus.Capture stamps the frames it
  writes), and a sender may reuse its Message and its data buffer at once
  (the drives pack every TPDO into one preallocated bytearray);
* each receiver's queue is a ``collections.deque`` (append and popleft are
  atomic in CPython, so a sender in another thread needs no lock), with a
  ``threading.Event`` only for a receive that waits; ``recv(timeout=0)``
  on an empty bus is one failed popleft, without queue.Queue's lock and
  condition.

Registered through python-can's ``can.interface`` entry point
(pyproject.toml), so ``-i drsc_inproc``, ``CAN_INTERFACE=drsc_inproc`` and
``can.Bus(interface="drsc_inproc")`` select it like any interface, and
python-can's own ``BusABC.recv`` (filters), notifiers, loggers and the
project's fault wrappers work on it unchanged. hil.run uses it for the
private in-process bus of a run with no bus configured. Not RT-safe to
open or shut down; ``send`` and ``recv`` allocate one Message per frame and
receiver and take no lock.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any

from can import CanOperationError, Message
from can.bus import BusABC, CanProtocol

__all__ = ["InprocBus"]

#: channel -> the receivers on it: (its queue, its wake-up event), in the order the buses were opened
_channels: dict[Any, list[tuple[collections.deque, threading.Event]]] = {}
_channels_lock = threading.Lock()


class InprocBus(BusABC):
    """An in-process CAN bus on ``channel`` (any hashable value); see the module docstring."""

    def __init__(
        self,
        channel: Any = "channel-0",
        receive_own_messages: bool = False,
        preserve_timestamps: bool = False,
        protocol: CanProtocol = CanProtocol.CAN_20,
        **kwargs: Any,
    ) -> None:
        super().__init__(channel=channel, receive_own_messages=receive_own_messages, **kwargs)
        self.channel_id = channel
        self.channel_info = f"in-process bus channel {channel}"
        self._can_protocol = protocol
        self.receive_own_messages = receive_own_messages
        self.preserve_timestamps = preserve_timestamps
        self._queue: collections.deque = collections.deque()
        self._event = threading.Event()
        self._open = True
        with _channels_lock:
            peers = _channels.setdefault(channel, [])
            peers.append((self._queue, self._event))
            # the list is replaced, never changed in place: a send iterating over it needs no lock
            _channels[channel] = list(peers)

    def send(self, msg: Message, timeout: float | None = None) -> None:
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        own = self._queue
        for queue, event in _channels.get(self.channel_id, ()):
            if queue is own and not self.receive_own_messages:
                continue
            queue.append(
                Message(
                    timestamp=timestamp,
                    arbitration_id=msg.arbitration_id,
                    is_extended_id=msg.is_extended_id,
                    is_remote_frame=msg.is_remote_frame,
                    is_error_frame=msg.is_error_frame,
                    channel=self.channel_id,
                    dlc=msg.dlc,
                    data=bytearray(msg.data),  # a bytearray is kept as given: each receiver its own copy
                    is_fd=msg.is_fd,
                    is_rx=queue is not own,
                    bitrate_switch=msg.bitrate_switch,
                    error_state_indicator=msg.error_state_indicator,
                )
            )
            event.set()

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        queue = self._queue
        try:
            return queue.popleft(), False
        except IndexError:
            pass
        if timeout is not None and timeout <= 0.0:
            return None, False
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            self._event.clear()
            try:  # a frame appended between the failed popleft and clear() set the event before it was cleared
                return queue.popleft(), False
            except IndexError:
                pass
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0.0:
                return None, False
            self._event.wait(left)
            if not self._open:
                raise CanOperationError("Cannot operate on a closed bus")

    def shutdown(self) -> None:
        super().shutdown()
        if not self._open:
            return
        self._open = False
        with _channels_lock:
            peers = [p for p in _channels.get(self.channel_id, []) if p[0] is not self._queue]
            if peers:
                _channels[self.channel_id] = peers
            else:
                _channels.pop(self.channel_id, None)
        self._event.set()  # a receive waiting in another thread wakes up and sees the bus closed

    @staticmethod
    def _detect_available_configs() -> list[dict]:
        with _channels_lock:
            return [{"interface": "drsc_inproc", "channel": ch} for ch in _channels]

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
  its slots set from the sent one's fields as the constructor would set
  them (about 0.8 us), where ``virtual`` deep-copies it once per receiver
  (about 15 us here); a receiver may modify what it got (hil.bus.Capture
  stamps the frames it writes), and a sender may reuse its Message and its
  data buffer at once (the drives pack every TPDO into one preallocated
  bytearray);
* each receiver's queue is a ``collections.deque`` (append and popleft are
  atomic in CPython, so a sender in another thread needs no lock), with a
  ``threading.Event`` set only while a receive waits on it; ``recv`` with a
  frame waiting is one popleft, and ``recv(timeout=0)``
  on an empty bus one failed popleft, without queue.Queue's lock and
  condition or BusABC.recv's loop (which does the rest: waits);
* python-can's filters (``can_filters``, ``set_filters``) are applied when
  a frame arrives, as a CAN controller's acceptance filters and SocketCAN's
  are: a frame a receiver does not accept is never built for it (frames
  already queued when the filters change stay queued).

Registered through python-can's ``can.interface`` entry point
(pyproject.toml), so ``-i drsc_inproc``, ``CAN_INTERFACE=drsc_inproc`` and
``can.Bus(interface="drsc_inproc")`` select it like any interface, and
python-can's own ``BusABC.recv`` (waits), notifiers, loggers and the
project's fault wrappers work on it unchanged. hil.run uses it for the
private in-process bus of a run with no bus configured. Not RT-safe to
open or shut down; ``send`` and ``recv`` allocate one Message per frame and
receiver and take no lock.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from typing import Any

from can import CanOperationError, Message
from can.bus import BusABC, CanProtocol

__all__ = ["InprocBus"]

#: channel -> the buses open on it, in the order they were opened
_channels: dict[Any, list[InprocBus]] = {}
_channels_lock = threading.Lock()
_new_message = Message.__new__
_LOG = logging.getLogger("can.bus")  # BusABC.recv's logger and message
_log_enabled = _LOG.isEnabledFor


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
        self._waiting = False  # a receive with a timeout is waiting on _event
        self._open = True
        with _channels_lock:
            peers = _channels.setdefault(channel, [])
            peers.append(self)
            # the list is replaced, never changed in place: a send iterating over it needs no lock
            _channels[channel] = list(peers)

    def send(self, msg: Message, timeout: float | None = None) -> None:
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        channel = self.channel_id
        arbitration_id, is_extended_id, dlc, data = msg.arbitration_id, msg.is_extended_id, msg.dlc, msg.data
        is_remote_frame, is_error_frame, is_fd = msg.is_remote_frame, msg.is_error_frame, msg.is_fd
        bitrate_switch, error_state_indicator = msg.bitrate_switch, msg.error_state_indicator
        for peer in _channels.get(channel, ()):
            own = peer is self
            if own and not self.receive_own_messages:
                continue
            accept = peer._accept
            if accept is not None:  # the receiver's filters, applied on arrival (as SocketCAN's are)
                for masked_id, mask, extended in accept:
                    if (arbitration_id & mask) == masked_id and (extended is None or extended == is_extended_id):
                        break
                else:
                    continue
            # what Message(...) would build from these fields (its __init__ keeps a bytearray as given), without
            # the call: every slot set, each receiver its own copy of the data
            m = _new_message(Message)
            m.timestamp = timestamp
            m.arbitration_id = arbitration_id
            m.is_extended_id = is_extended_id
            m.is_remote_frame = is_remote_frame
            m.is_error_frame = is_error_frame
            m.channel = channel
            m.dlc = dlc
            m.data = bytearray() if is_remote_frame else bytearray(data)
            m.is_fd = is_fd
            m.is_rx = not own
            m.bitrate_switch = bitrate_switch
            m.error_state_indicator = error_state_indicator
            peer._queue.append(m)
            if peer._waiting:  # a receive is waiting (or about to): wake it
                peer._event.set()

    def recv(self, timeout: float | None = None) -> Message | None:
        """BusABC.recv, with a frame waiting taken without BusABC's loop (the cyclic case; filtered on arrival)."""
        if self._open:
            try:
                msg = self._queue.popleft()
            except IndexError:
                if timeout is not None and timeout <= 0.0:
                    return None  # an empty poll
            else:
                if _log_enabled(self.RECV_LOGGING_LEVEL):
                    _LOG.log(self.RECV_LOGGING_LEVEL, "Received: %s", msg)
                return msg
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        queue = self._queue
        try:
            return queue.popleft(), True
        except IndexError:
            pass
        if timeout is not None and timeout <= 0.0:
            return None, True
        deadline = None if timeout is None else time.monotonic() + timeout
        self._waiting = True  # from now on a sender sets the event (before: the popleft below finds its frame)
        try:
            while True:
                self._event.clear()
                try:  # a frame appended between the failed popleft and clear() set the event before it was cleared
                    return queue.popleft(), True
                except IndexError:
                    pass
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0.0:
                    return None, True
                self._event.wait(left)
                if not self._open:
                    raise CanOperationError("Cannot operate on a closed bus")
        finally:
            self._waiting = False

    def _apply_filters(self, filters) -> None:
        """python-can's set_filters (and the constructor's ``can_filters``): from now on frames are filtered on
        arrival, as a CAN controller's acceptance filters or SocketCAN's do (frames already queued stay)."""
        self._accept = (
            None
            if not filters
            else tuple((f["can_id"] & f["can_mask"], f["can_mask"], f.get("extended")) for f in filters)
        )

    def shutdown(self) -> None:
        super().shutdown()
        if not self._open:
            return
        self._open = False
        with _channels_lock:
            peers = [p for p in _channels.get(self.channel_id, []) if p is not self]
            if peers:
                _channels[self.channel_id] = peers
            else:
                _channels.pop(self.channel_id, None)
        self._event.set()  # a receive waiting in another thread wakes up and sees the bus closed

    @staticmethod
    def _detect_available_configs() -> list[dict]:
        with _channels_lock:
            return [{"interface": "drsc_inproc", "channel": ch} for ch in _channels]

"""A CiA 301 SDO server (expedited and segmented transfers) over an object access interface; pure protocol, no bus.

``SdoServer(read, write)`` answers one request at a time: ``on_request(data)``
returns the 8-byte response (or None where CiA 301 has none: a client's
abort). ``read(index, sub)`` returns the object's bytes; ``write(index, sub,
data, size_indicated)`` stores them; either raises ``SdoAbort(code)`` to
refuse (the owner checks existence, sub-index, access, size, device state).

CiA 301 (7.2.4.3) as implemented here:

* initiate download (ccs 1): expedited with the size indicated (``s = 1``:
  4 - n data bytes) or not (``s = 0``: the 4 data bytes are "unspecified";
  the owner takes as many as the object's type has); segmented with or
  without the size in bytes 4-7; a size indicated that differs from the
  object's is refused before any segment (0x06070012 too high / 0x06070013
  too low, from the owner's ``size_of``);
* download segment (ccs 0) and upload segment (ccs 3): 7 bytes a segment, the
  toggle bit checked (0x05030000), ``c`` marks the last;
* initiate upload (ccs 2): expedited up to 4 bytes, size always indicated;
  longer values segmented with the size indicated;
* block upload / download (ccs 5, 6) are not supported: abort 0x05040001
  naming the object addressed (CiA 301 lets a server refuse them; a client
  then falls back to segmented transfer);
* a client's abort (ccs 4) ends the transfer in progress, no response;
* any other command specifier, or a segment with no transfer in progress:
  abort 0x05040001. Every abort names the object the request addressed
  (bytes 1-3 of an initiate request; the transfer's object for a segment).

Not RT-safe (SDO is the configuration path).
"""

from __future__ import annotations

import struct

__all__ = ["SdoAbort", "SdoServer", "ABORT"]

#: CiA 301 SDO abort codes used by the drive
ABORT = {
    "toggle": 0x05030000,  # toggle bit not alternated
    "command": 0x05040001,  # client/server command specifier not valid or unknown
    "write-only": 0x06010001,  # attempt to read a write only object
    "read-only": 0x06010002,  # attempt to write a read only object
    "no-object": 0x06020000,  # object does not exist in the object dictionary
    "not-mappable": 0x06040041,  # object cannot be mapped to the PDO
    "pdo-length": 0x06040042,  # number and length of the objects to be mapped would exceed PDO length
    "length": 0x06070010,  # data type does not match, length of service parameter does not match
    "too-long": 0x06070012,  # data type does not match, length of service parameter too high
    "too-short": 0x06070013,  # data type does not match, length of service parameter too low
    "no-sub-index": 0x06090011,  # sub-index does not exist
    "value-range": 0x06090030,  # invalid value for parameter (download only)
    "general": 0x08000000,  # general error
    "device-state": 0x08000022,  # data cannot be transferred or stored because of the present device state
}

_MUX = struct.Struct("<HB")
_ABORT = struct.Struct("<BHBI")
_SEGMENT = 7  # data bytes per segment


class SdoAbort(Exception):
    """An SDO request refused with the CiA 301 abort ``code``."""

    def __init__(self, code: int):
        super().__init__(f"SDO abort 0x{code:08X}")
        self.code = code


class SdoServer:
    """One SDO server channel (0x600 + n in, 0x580 + n out): the protocol state of one transfer at a time."""

    def __init__(self, read, write, size_of):
        self._read = read  # (index, sub) -> bytes
        self._write = write  # (index, sub, data: bytes, size_indicated: bool) -> None
        self._size_of = size_of  # (index, sub) -> bytes of the object's type (None: variable length)
        self.reset()

    def reset(self) -> None:
        """No transfer in progress (power-on, NMT reset communication)."""
        self._mux = (0, 0)
        self._upload: bytes | None = None  # what is left to upload
        self._download: bytearray | None = None  # what was received so far
        self._toggle = 0

    def on_request(self, data: bytes) -> bytes | None:
        data = bytes(data).ljust(8, b"\x00")
        ccs = data[0] >> 5
        try:
            if ccs == 1:
                return self._initiate_download(data)
            if ccs == 2:
                return self._initiate_upload(data)
            if ccs == 0:
                return self._download_segment(data)
            if ccs == 3:
                return self._upload_segment(data)
            if ccs == 4:  # the client aborts: no answer
                self.reset()
                return None
            # block transfers (ccs 5, 6) are not supported; ccs 7 is no service: name the object in bytes 1-3
            self._mux = _MUX.unpack_from(data, 1)
            raise SdoAbort(ABORT["command"])
        except SdoAbort as exc:
            index, sub = self._mux
            self.reset()
            return _ABORT.pack(0x80, index, sub, exc.code)

    # ------------------------------------------------------------ download (client -> server)
    def _initiate_download(self, data: bytes) -> bytes:
        index, sub = self._mux = _MUX.unpack_from(data, 1)
        self._upload = self._download = None
        cmd = data[0]
        expedited, size_indicated = bool(cmd & 0x02), bool(cmd & 0x01)
        if expedited:
            n = 4 - ((cmd >> 2) & 0x3) if size_indicated else 4
            self._write(index, sub, data[4 : 4 + n], size_indicated)
        else:
            if size_indicated:
                self._check_size(index, sub, struct.unpack_from("<I", data, 4)[0])
            self._download = bytearray()
            self._toggle = 0
        return bytes([0x60]) + data[1:4] + b"\x00\x00\x00\x00"

    def _download_segment(self, data: bytes) -> bytes:
        if self._download is None:
            raise SdoAbort(ABORT["command"])
        cmd = data[0]
        if (cmd >> 4) & 1 != self._toggle:
            raise SdoAbort(ABORT["toggle"])
        n = _SEGMENT - ((cmd >> 1) & 0x7)
        self._download += data[1 : 1 + n]
        response = bytes([0x20 | self._toggle << 4]) + bytes(7)
        self._toggle ^= 1
        if cmd & 0x01:  # the last segment
            index, sub = self._mux
            buf, self._download = bytes(self._download), None
            self._write(index, sub, buf, True)
        return response

    def _check_size(self, index: int, sub: int, size: int) -> None:
        want = self._size_of(index, sub)  # also raises the object's own abort (missing object, sub-index)
        if want is not None and size != want:
            raise SdoAbort(ABORT["too-long"] if size > want else ABORT["too-short"])

    # ------------------------------------------------------------ upload (server -> client)
    def _initiate_upload(self, data: bytes) -> bytes:
        index, sub = self._mux = _MUX.unpack_from(data, 1)
        self._upload = self._download = None
        value = self._read(index, sub)
        if len(value) <= 4:
            cmd = 0x40 | (4 - len(value)) << 2 | 0x02 | 0x01
            return bytes([cmd]) + data[1:4] + value.ljust(4, b"\x00")
        self._upload = value
        self._toggle = 0
        return bytes([0x41]) + data[1:4] + struct.pack("<I", len(value))

    def _upload_segment(self, data: bytes) -> bytes:
        if self._upload is None:
            raise SdoAbort(ABORT["command"])
        if (data[0] >> 4) & 1 != self._toggle:
            raise SdoAbort(ABORT["toggle"])
        chunk, self._upload = self._upload[:_SEGMENT], self._upload[_SEGMENT:]
        last = not self._upload
        cmd = self._toggle << 4 | (_SEGMENT - len(chunk)) << 1 | (1 if last else 0)
        self._toggle ^= 1
        if last:
            self._upload = None
        return bytes([cmd]) + chunk.ljust(_SEGMENT, b"\x00")

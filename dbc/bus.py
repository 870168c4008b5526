"""Opening a python-can bus by python-can's own conventions, and the embedded hub; frames to and from python-can.

`open_bus(interface, channel, bitrate)`: explicit arguments win; what is not
given comes from python-can's configuration (CAN_INTERFACE / CAN_CHANNEL /
CAN_BITRATE, ~/.canrc, ...), exactly as can.Bus resolves it. The embedded
default is a python-can-remote hub hosting a `virtual` bus on 127.0.0.1
(tools/harness/hub.py); a node reaches it with interface "remote" and channel
"ws://127.0.0.1:PORT/".
"""
from __future__ import annotations

import json
import random
import select
import socket
import struct

import can

from dbc.frames import EFF_MASK, FD_LENGTHS, MAX_DLC, SFF_MASK, make_can_id, split_can_id
from dbc.remote import RemoteError, WebsocketClosed


class BusError(Exception):
    """The bus could not be opened: printed as one line by the command line."""


def open_bus(interface: str | None = None, channel: str | None = None,
             bitrate: int | None = None, **extra) -> can.BusABC:
    """can.Bus with only the given arguments, so python-can's configuration fills the rest."""
    kwargs = {k: v for k, v in (("interface", interface), ("channel", channel),
                                ("bitrate", bitrate)) if v is not None}
    kwargs.update(extra)
    if kwargs.get("interface") == "socketcan":
        kwargs.setdefault("fd", True)  # the secured control frames are CAN FD (20 bytes)
    try:
        bus = can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise BusError(f"cannot open the CAN bus {kwargs or '(python-can configuration)'}: {exc}") from None
    if hasattr(bus, "remote_protocol"):  # python-can-remote's client (the embedded hub)
        _lighter_remote_client(bus)
    return bus


def _lighter_remote_client(bus) -> None:
    """The remote client's per-frame costs, frames unchanged: TCP_NODELAY on its socket (a
    lockstep node writes several small frames in a row and then waits for the answer), the
    websocket's client masking (RFC 6455 5.3) as one integer XOR instead of a Python loop
    over the bytes (upstream WebSocket.send_frame, otherwise the same frame), and buffered
    reads (send_frames and frame_receiver below use them)."""
    ws = getattr(bus.remote_protocol, "_ws", None)
    sock = getattr(ws, "socket", None)
    if ws is None or sock is None or not getattr(ws, "mask", False):
        return
    try:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    except OSError:
        pass

    def send_frame(opcode, data=b""):
        """Upstream's masked client frame, the mask applied as one integer XOR."""
        length = len(data)
        if length <= 125:
            head = bytearray((opcode | 0x80, 0x80 | length))
        elif length <= 65535:
            head = bytearray((opcode | 0x80, 0x80 | 126)) + struct.pack(">H", length)
        else:
            head = bytearray((opcode | 0x80, 0x80 | 127)) + struct.pack(">Q", length)
        mask = random.getrandbits(32).to_bytes(4, "big")
        head += mask
        if length:
            key = int.from_bytes((mask * (length // 4 + 1))[:length], "big")
            head += (int.from_bytes(bytes(data), "big") ^ key).to_bytes(length, "big")
        with ws._send_lock:
            if not ws.closed:
                ws.socket.sendall(head)

    ws.send_frame = send_frame

    ws._rbuf = b""

    def wait(timeout=None):
        """Data is available: buffered, or on the socket (upstream's select)."""
        return bool(ws._rbuf) or bool(select.select([sock], [], [], timeout)[0])

    def read_exactly(n):
        """Upstream's read of n bytes, buffered: one recv takes whatever frames have arrived
        (the hub relays a node's frames of a period together), not three recv calls a frame."""
        buf = ws._rbuf
        while len(buf) < n:
            chunk = sock.recv(65536)
            if not chunk:
                raise WebsocketClosed(1006, "Socket closed unexpectedly")
            buf = buf + chunk if buf else chunk
        ws._rbuf = buf[n:]
        return bytearray(buf[:n])

    ws.wait = wait
    ws._read_exactly = read_exactly


#: python-can-remote's binary frame (can_remote.protocol): type byte 1, then timestamp (>d),
#: arbitration id (>I), DLC, flags (extended, remote, error, FD, BRS, ESI), then the data
_BINARY_HEAD = struct.Struct(">BdIBB")
_IS_EXTENDED_ID, _IS_REMOTE_FRAME, _IS_ERROR_FRAME, _IS_FD, _IS_BRS = 0x1, 0x2, 0x4, 0x8, 0x10
_IS_ESI = 0x20
_KNOWN_FLAGS = 0x3F


def binary_message_problem(data) -> str | None:
    """Why `data` is not a well-formed python-can-remote binary frame message, or None if it
    is: type byte 1 and a whole header, an identifier within its 11 or 29 bits, known flags,
    a DLC that matches the data (none for a remote frame), at most 8 data bytes for classic
    CAN and a CAN FD length (0..8, 12, 16, 20, 24, 32, 48, 64) for FD. The hub drops (and
    disconnects the sender of) any other; a node skips it."""
    if len(data) < _BINARY_HEAD.size or data[0] != 1:
        return f"{len(data)}-byte message is not a whole frame header"
    _, _, arb, dlc, flags = _BINARY_HEAD.unpack_from(data)
    n = len(data) - _BINARY_HEAD.size
    if flags & ~_KNOWN_FLAGS:
        return f"unknown flags 0x{flags:02x}"
    if arb > (EFF_MASK if flags & _IS_EXTENDED_ID else SFF_MASK):
        return f"identifier 0x{arb:x} out of range"
    fd = bool(flags & _IS_FD)
    if not fd and flags & (_IS_BRS | _IS_ESI):
        return "bit-rate switch or ESI on a classic frame"
    if flags & _IS_REMOTE_FRAME:
        if fd or n or dlc > MAX_DLC:
            return "remote frame with data, FD or DLC above 8"
        return None
    if dlc != n:
        return f"DLC {dlc} but {n} data bytes"
    if not (n <= MAX_DLC or (fd and n in FD_LENGTHS)):
        return f"{n} data bytes is no {'CAN FD' if fd else 'classic CAN'} length"
    return None


def _remote_ws(bus):
    """The websocket of a python-can-remote client made lighter by open_bus (binary protocol),
    or None (another interface: frames go through python-can's send and recv)."""
    proto = getattr(bus, "remote_protocol", None)
    ws = getattr(proto, "_ws", None)
    if ws is None or not getattr(proto, "_use_binary", False) or not hasattr(ws, "_rbuf"):
        return None
    return ws


def remote_payload(cid: int, data: bytes) -> bytes:
    """The python-can-remote binary message of bus.send(message(cid, data)), byte for byte
    (upstream's RemoteProtocolBase.send_msg; timestamp 0.0, as a new can.Message has)."""
    arb, ext, rtr, _ = split_can_id(cid)
    if rtr:
        return _BINARY_HEAD.pack(1, 0.0, arb, 0, _IS_REMOTE_FRAME | (_IS_EXTENDED_ID if ext else 0))
    flags = (_IS_EXTENDED_ID if ext else 0) | (_IS_FD | _IS_BRS if len(data) > MAX_DLC else 0)
    return _BINARY_HEAD.pack(1, 0.0, arb, len(data), flags) + bytes(data)


def send_frames(bus, frames) -> None:
    """Send [(can_id, payload), ...] in order, as bus.send(message(...)) of each does. To
    python-can-remote's hub the frames go as the same websocket messages in one write (one
    TCP segment, so the hub and the receivers wake once for them, not once a frame)."""
    ws = _remote_ws(bus)
    if ws is None:
        for cid, data in frames:
            bus.send(message(cid, data))
        return
    if not frames:
        return
    out = bytearray()
    for cid, data in frames:
        payload = remote_payload(cid, data)
        length = len(payload)  # < 126: at most 15 + 64 bytes
        mask = random.getrandbits(32).to_bytes(4, "big")
        key = int.from_bytes((mask * (length // 4 + 1))[:length], "big")
        out += bytes((0x80 | 0x2, 0x80 | length)) + mask
        out += (int.from_bytes(payload, "big") ^ key).to_bytes(length, "big")
    with ws._send_lock:
        if not ws.closed:
            ws.socket.sendall(out)


def frame_receiver(bus):
    """recv(timeout) -> (can_id, payload) of the next frame, or None (as bus.recv: a timeout,
    or an event that is not a frame). From python-can-remote's hub the binary message is read
    as it is, without a can.Message in between; other buses go through bus.recv."""
    ws = _remote_ws(bus)
    if ws is None:
        def recv(timeout=None):
            msg = bus.recv(timeout=timeout)
            return None if msg is None else (can_id(msg), bytes(msg.data))
        return recv
    proto = bus.remote_protocol
    unpack = _BINARY_HEAD.unpack_from

    def recv(timeout=None):
        while True:
            if not ws._rbuf:
                if not ws.wait(timeout):
                    return None
            data = ws.read()
            if isinstance(data, bytearray) and data and data[0] == 1:
                if binary_message_problem(data) is not None:
                    recv.malformed += 1  # no frame: the next one (a hub of ours drops it first)
                    continue
                _, _, arb, _, flags = unpack(data)
                return (make_can_id(arb, bool(flags & _IS_EXTENDED_ID),
                                    bool(flags & _IS_REMOTE_FRAME), bool(flags & _IS_ERROR_FRAME)),
                        bytes(data[15:]))
            # anything else (JSON) as upstream's recv would take it, already read
            return _upstream_event(proto, data)

    recv.malformed = 0  # messages skipped as not a well-formed frame
    return recv


def _upstream_event(proto, data):
    """What upstream's RemoteProtocolBase.recv makes of a message already read: a frame as
    (can_id, payload), an error raised, anything else None."""
    if isinstance(data, bytearray):
        return None
    try:
        event = json.loads(data)
    except ValueError:
        return None
    if isinstance(event, dict) and event.get("type") == "error":
        raise RemoteError(event.get("payload"))
    if isinstance(event, dict) and event.get("type") == "message":
        try:
            msg = can.Message(**event["payload"])
        except (TypeError, ValueError):  # not a frame's fields: nothing received
            return None
        return can_id(msg), bytes(msg.data)
    return None


def close_bus(bus) -> None:
    """Shut a bus down, ignoring a transport that is already gone (the hub stopped first)."""
    try:
        bus.shutdown()
    except Exception:  # noqa: BLE001 - nothing left to do with a dead transport
        # the interface failed before python-can's own bookkeeping: do that part, or the
        # bus's __del__ tries again at exit and prints a traceback
        can.BusABC.shutdown(bus)


def can_id(msg: can.Message) -> int:
    """The SocketCAN-style can_id of a received message (dbc/frames.py): identifier and flags."""
    return make_can_id(msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame)


def message(cid: int, data: bytes) -> can.Message:
    """A python-can message for a can_id and payload (a remote frame carries no data); more
    than 8 bytes make a CAN FD frame with bit-rate switch (the secured control frames)."""
    arb, ext, rtr, _ = split_can_id(cid)
    if rtr:
        return can.Message(arbitration_id=arb, is_extended_id=ext, is_remote_frame=True, dlc=0)
    fd = len(data) > MAX_DLC
    return can.Message(arbitration_id=arb, data=data, is_extended_id=ext, is_fd=fd,
                       bitrate_switch=fd)

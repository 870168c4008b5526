"""The embedded bus: a python-can-remote server hosting a `virtual` bus, on loopback.

    python -m tools.harness.hub [--host 127.0.0.1] [--port 0] [--channel abs]

prints "PORT <n>" on stdout once it listens, then serves until SIGTERM (or
Ctrl-C). On the way out it closes every websocket client with a close frame
(status 1001, going away) and waits up to CLOSE_TIMEOUT for the clients'
answers, so a client sees the hub end, not a connection that broke
(python-can-remote's client raises WebsocketClosed with that status from
recv; tools/harness/logger.py ends on it with one line).
It binds 127.0.0.1 unless --host says otherwise (docs/ARCHITECTURE.md warns
against other addresses: the hub has no authentication).

The relay (RelayProtocol): a frame from a client of the binary protocol goes from that
client's reader thread straight to the other clients, its bytes as they came with the
hub's arrival time written into the timestamp field, as python-can-remote's binary
protocol carries it. Upstream instead parses it into a can.Message, hands it to a
`virtual` bus, which deep-copies it into every other client's queue, and a sender thread
per client turns each copy back into bytes: two thread hand-offs, one deepcopy and a
parse and a pack per frame and receiver (docs/BENCHMARKS.md, the profile). Every client
sees the same frames in the same order per sender as before (receive_own_messages off);
JSON-protocol clients (the trace page) get them as can.Messages; frames of JSON clients
and periodic tasks still take the virtual bus, which every client's sender thread serves.

The hub answers only the websocket and the files of python-can-remote's own
trace page: python-can-remote 0.3.0 joins its web/ folder with the raw
request path, so `GET /../../etc/hostname` would return any file the user
can read (docs/RELIABILITY.md, "The hub's trace page"). The handler here
serves from a list of the page's files made at start-up and answers 404 to
every other path.
"""
from __future__ import annotations

import collections
import json
import logging
import mimetypes
import os
import select
import shutil
import signal
import socket
import struct
import sys
import threading
import time
from urllib.parse import unquote, urlsplit

import can

from dbc.bus import binary_message_problem
from dbc.frames import EFF_MASK, FD_LENGTHS, MAX_DLC, SFF_MASK
from dbc.remote import (BINARY_MSG_STRUCT, IS_BRS, IS_ERROR_FRAME, IS_ESI, IS_EXTENDED_ID, IS_FD,
                        IS_REMOTE_FRAME, WEB_DIR, RemoteServer, RemoteServerProtocol,
                        get_accept_key, websocket as ws)
from tools.harness.proc import OneLineParser, exit_now

DEFAULT_HOST = "127.0.0.1"
GOING_AWAY = 1001  # RFC 6455 close status: the server is going down
CLOSE_TIMEOUT = 2.0  # s to wait for the clients to answer the close frame
SEND_POLL = 0.05  # s: how often a client's sender thread looks whether its client has gone
#: Bytes that may wait for one client beyond what its socket buffers take (a few thousand
#: frames); more, and the client is disconnected rather than stall the bus.
SEND_QUEUE_BYTES = 1 << 20
#: s a client may leave its socket full (read nothing) before it is disconnected.
SEND_STALL = 2.0
#: python-can-remote's binary frame: type byte 1, then timestamp (>d), id (>I), DLC, flags, data
BINARY_MESSAGE_TYPE = 1
_TIMESTAMP = struct.Struct(">d")


def listen(host: str, port: int) -> socket.socket:
    """A TCP socket listening on (host, port), as socketserver's TCPServer makes it
    (SO_REUSEADDR, backlog 5): clients may connect at once; their websocket handshake is
    answered when the server runs (make_server(listening=...))."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(5)
    except BaseException:
        sock.close()
        raise
    return sock


def page_files(web_dir: str) -> dict[str, tuple[str, str | None]]:
    """URL path -> (file, content encoding) for every file of the trace page under web_dir.

    "/" is index.html; "x.gz" is served as "x" with Content-Encoding gzip, as
    python-can-remote does. Nothing outside web_dir can be in the table.
    """
    table: dict[str, tuple[str, str | None]] = {}
    for folder, _, names in os.walk(web_dir):
        for name in names:
            path = os.path.join(folder, name)
            url = "/" + os.path.relpath(path, web_dir).replace(os.sep, "/")
            if url.endswith(".gz"):
                table[url[:-3]] = (path, "gzip")
            else:
                table.setdefault(url, (path, None))
    if "/index.html" in table:
        table["/"] = table["/index.html"]
    return table


def relay_protocol():
    """The RemoteServerProtocol subclass whose binary frames are relayed as bytes (above)."""
    class RelayWebSocket(ws.WebSocket):
        """Upstream's server side, with the client's masking undone on whole integers
        instead of byte by byte in Python, and reads buffered: one recv takes whatever
        frames have arrived (a node writes a period's frames in a row), not three recv
        calls per frame. Only the relay's reader thread reads (no select on the socket)."""

        _rbuf = b""

        def wait(self, timeout=None):
            """Data is available: buffered, or on the socket (upstream's select)."""
            return bool(self._rbuf) or super().wait(timeout)

        def _read_exactly(self, n):
            buf = self._rbuf
            while len(buf) < n:
                chunk = self.socket.recv(65536)
                if not chunk:
                    raise ws.WebsocketClosed(1006, "Socket closed unexpectedly")
                buf = buf + chunk if buf else chunk
            self._rbuf = buf[n:]
            return bytearray(buf[:n])

        def frame_ready(self) -> bool:
            """A whole websocket frame is buffered: read() returns it without waiting."""
            buf = self._rbuf
            if len(buf) < 2:
                return False
            length, at = buf[1] & 0x7F, 2
            if length >= 126:
                at = 4 if length == 126 else 10
                if len(buf) < at:
                    return False
                length = int.from_bytes(buf[2:at], "big")
            if buf[1] & 0x80:
                at += 4
            return len(buf) >= at + length

        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            self._out_lock = threading.Lock()
            self._drained = threading.Condition(self._out_lock)
            self._pending: collections.deque = collections.deque()  # bytes not yet on the socket
            self._pending_bytes = 0
            self._writer: threading.Thread | None = None
            self.cut_off = False  # disconnected for not reading
            try:
                host, port = self.socket.getpeername()[:2]
                self.name = f"{host}:{port}"
            except OSError:
                self.name = "?"

        def send_frames(self, payloads) -> None:
            """Upstream's send_frame(BINARY, p) for each payload, the frames in one write."""
            out = bytearray()
            for data in payloads:
                length = len(data)
                if length <= 125:
                    out += bytes((0x80 | ws.BINARY, length))
                elif length <= 65535:
                    out += bytes((0x80 | ws.BINARY, 126)) + struct.pack(">H", length)
                else:
                    out += bytes((0x80 | ws.BINARY, 127)) + struct.pack(">Q", length)
                out += data
            self._write(out)

        def send_frame(self, opcode, data=b"") -> None:
            """Upstream's unmasked server frame (JSON messages, pongs, the close frame), through
            the same bounded writer as the relayed frames, so the order on the socket is kept."""
            length = len(data)
            if length <= 125:
                head = bytes((0x80 | opcode, length))
            elif length <= 65535:
                head = bytes((0x80 | opcode, 126)) + struct.pack(">H", length)
            else:
                head = bytes((0x80 | opcode, 127)) + struct.pack(">Q", length)
            self._write(head + bytes(data))

        def _write(self, out) -> None:
            """Put `out` on the socket without ever blocking the caller (the relay): straight
            away while the client keeps up, else behind what waits for it, drained by a writer
            thread of this client. A client that lets more than SEND_QUEUE_BYTES wait, or does
            not read for SEND_STALL s, is disconnected (one line): it cannot stall the others."""
            with self._out_lock:
                if self.closed or self.cut_off:
                    return
                if not self._pending:
                    try:
                        n = self.socket.send(out, socket.MSG_DONTWAIT)
                    except (BlockingIOError, InterruptedError):
                        n = 0
                    except (OSError, ValueError):  # the client has gone (as in _drain)
                        self.cut_off = True
                        return
                    if n == len(out):
                        return
                    out = out[n:]
                if self._pending_bytes + len(out) > SEND_QUEUE_BYTES:
                    self._cut(f"{self._pending_bytes + len(out)} bytes waiting for it")
                    return
                self._pending.append(bytes(out))
                self._pending_bytes += len(out)
                if self._writer is None:
                    self._writer = threading.Thread(target=self._drain, daemon=True,
                                                    name=f"hub-writer-{self.name}")
                    self._writer.start()

        def _drain(self) -> None:
            """The writer thread: what waits for this client, in order, until none is left."""
            while True:
                with self._out_lock:
                    if not self._pending or self.closed or self.cut_off:
                        self._pending.clear()
                        self._pending_bytes = 0
                        self._writer = None
                        self._drained.notify_all()
                        return
                    chunk = self._pending[0]
                try:
                    writable = select.select([], [self.socket], [], SEND_STALL)[1]
                    n = self.socket.send(chunk, socket.MSG_DONTWAIT) if writable else None
                except (BlockingIOError, InterruptedError):
                    continue
                except (OSError, ValueError):  # the client has gone: its handler ends it
                    n = -1
                with self._out_lock:
                    if n is None:
                        self._cut(f"it read nothing for {SEND_STALL:g} s")
                    elif n < 0:
                        self.cut_off = True
                    elif n == len(chunk):
                        self._pending.popleft()
                    else:
                        self._pending[0] = chunk[n:]
                    if n is not None and n > 0:
                        self._pending_bytes -= n

        def _cut(self, why: str) -> None:
            """Disconnect this client for not reading (caller holds _out_lock)."""
            self.cut_off = True
            print(f"hub: client {self.name} disconnected: {why} (a client that does not read "
                  "the bus)", file=sys.stderr, flush=True)
            try:
                self.socket.shutdown(socket.SHUT_RDWR)  # its reader thread ends, and the relay
            except OSError:
                pass

        def close(self, status=None, reason="") -> None:
            """Upstream's close: the close frame after what still waits for the client (up to
            CLOSE_TIMEOUT), then the write side shut."""
            if self.closed:
                return
            payload = struct.pack(">H", status) + reason.encode("utf-8") if status else b""
            self.send_frame(ws.CLOSE, payload)
            with self._out_lock:
                self._drained.wait_for(lambda: not self._pending or self.cut_off, CLOSE_TIMEOUT)
                try:
                    self.socket.shutdown(socket.SHUT_WR)
                except OSError:
                    pass
                self.closed = True

        def read_frame(self):
            """(opcode, payload) of the next websocket frame, unmasked."""
            b1, b2 = self._read_exactly(2)
            length = b2 & 0x7F
            if length == 126:
                length, = struct.unpack(">H", self._read_exactly(2))
            elif length == 127:
                length, = struct.unpack(">Q", self._read_exactly(8))
            mask = self._read_exactly(4) if b2 & 0x80 else None
            data = self._read_exactly(length)
            if mask is not None and length:
                key = int.from_bytes((bytes(mask) * (length // 4 + 1))[:length], "big")
                data = bytearray((int.from_bytes(data, "big") ^ key).to_bytes(length, "big"))
            return b1 & 0xF, data

    relay_lock = threading.Lock()  # one frame relayed at a time (RelayProtocol.relay)

    class RelayProtocol(RemoteServerProtocol):
        """One client of the hub; `peers` is the server's list of clients (shared)."""

        def __init__(self, config, websocket, peers) -> None:
            self.peers = peers
            self.relaying = False
            super().__init__(config, websocket)

        def send_bus_response(self, channel_info) -> None:
            """Join the relay before the client hears it is connected (as upstream's virtual
            bus queue exists before the response): no frame sent after it is missed."""
            self.relaying = True
            self.peers.append(self)
            super().send_bus_response(channel_info)

        def _send_to_client(self) -> None:
            """Upstream's sender thread (the virtual bus's frames: JSON clients, periodic
            tasks) polling every SEND_POLL s instead of 0.5: a client's handler ends, and the
            hub can stop, once this thread has seen `running` go false."""
            while self.running:
                try:
                    msg = self.bus.recv(SEND_POLL)
                except Exception as e:  # noqa: BLE001 - as upstream
                    logging.getLogger(__name__).exception(e)
                    self.send_error(e)
                else:
                    if msg is not None:
                        self.send_msg(msg)
            self.bus.shutdown()

        def run(self) -> None:
            """Upstream's client loop; the client leaves the relay when it ends."""
            try:
                super().run()
            finally:
                self.relaying = False
                if self in self.peers:
                    self.peers.remove(self)

        def _receive_from_client(self) -> None:
            """Frames from the client: binary ones relayed, the rest as upstream. The binary
            frames that have arrived together (a node's frames of a period, sent in one
            write) are relayed together, in their order."""
            ws_ = self._ws
            batch: list = []
            while self.running:
                if batch and not ws_.frame_ready():
                    self.relay(batch)
                    batch = []
                try:
                    data = ws_.read()
                except ws.WebsocketClosed as exc:
                    logging.getLogger(__name__).info("Websocket closed: %s", exc)
                    break
                if isinstance(data, bytearray) and data and data[0] == BINARY_MESSAGE_TYPE \
                        and self._use_binary:
                    problem = binary_message_problem(data)
                    if problem is None:
                        batch.append(data)
                        continue
                    if batch:  # what the client sent before the bad one is good
                        self.relay(batch)
                        batch = []
                    self.refuse(problem)
                    break
                if batch:
                    self.relay(batch)
                    batch = []
                problem = self._dispatch(data)
                if problem is not None:
                    self.refuse(problem)
                    break
            if batch:
                self.relay(batch)

        def refuse(self, problem: str) -> None:
            """Drop a malformed message and disconnect its sender, with one line: it reaches
            no other client."""
            self.relaying = False
            self.running = False
            print(f"hub: client {self._ws.name} sent a malformed message ({problem}): dropped, "
                  "client disconnected", file=sys.stderr, flush=True)
            try:
                self._ws.socket.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

        def relay(self, batch: list) -> None:
            """Binary frames (in order) to every other client, each stamped with the hub's time
            (as the virtual bus stamps its copies). One relay at a time: a frame has reached
            every client before a frame sent in answer to it is relayed, so every client (the
            logger too) sees an answer after its cause, as on one CAN bus."""
            with relay_lock:
                for data in batch:
                    _TIMESTAMP.pack_into(data, 1, time.time())
                msgs = None
                for peer in reversed(tuple(self.peers)):  # the nodes joined after the logger
                    if peer is self or not peer.relaying:
                        continue
                    try:
                        if peer._use_binary:
                            peer._ws.send_frames(batch)
                        else:  # a JSON client: as upstream, from a can.Message
                            if msgs is None:
                                msgs = [self._parse(data) for data in batch]
                            for msg in msgs:
                                peer.send_msg(msg)
                    except OSError:  # that client is gone; its own handler ends it
                        pass

        def _parse(self, data: bytearray):
            """The can.Message of a binary frame (upstream's decoding)."""
            timestamp, arb_id, dlc, flags = BINARY_MSG_STRUCT.unpack_from(data, 1)
            return can.Message(timestamp=timestamp, arbitration_id=arb_id, dlc=dlc,
                               is_extended_id=bool(flags & IS_EXTENDED_ID),
                               is_remote_frame=bool(flags & IS_REMOTE_FRAME),
                               is_error_frame=bool(flags & IS_ERROR_FRAME),
                               is_fd=bool(flags & IS_FD), bitrate_switch=bool(flags & IS_BRS),
                               error_state_indicator=bool(flags & IS_ESI), data=data[15:])

        def _dispatch(self, data) -> str | None:
            """Anything else as upstream's loop handles it (JSON frames, periodic tasks); the
            reason if the message is malformed (not a frame's fields, or not a CAN frame)."""
            try:
                return self._dispatch_event(data)
            except (TypeError, ValueError, KeyError, AttributeError) as exc:
                return f"{type(exc).__name__}: {exc}"[:120]

        def _dispatch_event(self, data) -> str | None:
            if isinstance(data, bytearray):
                if data and data[0] == BINARY_MESSAGE_TYPE:  # binary, but the JSON protocol
                    problem = binary_message_problem(data)
                    if problem is not None:
                        return problem
                    event = self._parse(data)
                else:
                    event = None
            else:
                try:
                    event = json.loads(data)
                except ValueError:
                    return None
                if isinstance(event, dict) and event.get("type") == "message":
                    event = can.Message(**event["payload"])
            if event is None:
                return None
            if isinstance(event, can.Message):
                problem = message_problem(event)
                if problem is not None:
                    return problem
                self.bus.send(event)
            elif isinstance(event, dict) and event.get("type") == "periodic_start":
                msg = can.Message(**event["payload"]["msg"])
                problem = message_problem(msg)
                if problem is not None:
                    return problem
                arb_id = msg.arbitration_id
                if arb_id in self._send_tasks:
                    self._send_tasks[arb_id].modify_data(msg)
                else:
                    self._send_tasks[arb_id] = self.bus.send_periodic(
                        msg, event["payload"]["period"], event["payload"].get("duration"))
            elif isinstance(event, dict) and event.get("type") == "periodic_stop":
                task = self._send_tasks.pop(event["payload"], None)
                if task is not None:
                    task.stop()
            return None

    return RelayWebSocket, RelayProtocol


def message_problem(msg) -> str | None:
    """Why a can.Message from a JSON client is not a frame a CAN bus could carry, or None."""
    n = len(msg.data)
    if msg.arbitration_id < 0 or msg.arbitration_id > (EFF_MASK if msg.is_extended_id else SFF_MASK):
        return f"identifier 0x{msg.arbitration_id:x} out of range"
    if n > MAX_DLC and not (msg.is_fd and n in FD_LENGTHS):
        return f"{n} data bytes is no {'CAN FD' if msg.is_fd else 'classic CAN'} length"
    return None


def safe_handler(base):
    """A subclass of python-can-remote's request handler that serves only the page's own files."""
    files = page_files(WEB_DIR)

    relay_ws, relay = relay_protocol()

    class PageOnlyHandler(base):
        """The websocket as upstream, with the relay (RelayProtocol); plain GETs only for the
        trace page's files, else 404."""

        def start_websocket(self) -> None:
            self.send_response(101)
            self.send_header("Upgrade", "WebSocket")
            self.send_header("Connection", "Upgrade")
            self.send_header("Sec-WebSocket-Accept",
                             get_accept_key(self.headers["Sec-WebSocket-Key"]))
            offered = self.headers.get("Sec-WebSocket-Protocol", "can.json.v1")
            offered = [p.strip() for p in offered.split(",")]
            protocol = "can.binary+json.v1" if "can.binary+json.v1" in offered else "can.json.v1"
            self.send_header("Sec-WebSocket-Protocol", protocol)
            self.end_headers()
            if not hasattr(self.server, "relay_peers"):
                self.server.relay_peers = []
            client = relay(self.server.config, relay_ws(None, protocol, sock=self.request),
                           self.server.relay_peers)
            self.server.clients.append(client)
            try:
                client.run()
            finally:
                self.server.clients.remove(client)

        def send_trace_webpage(self) -> None:
            url = unquote(urlsplit(self.path).path)
            entry = files.get(url)
            if entry is None:
                self.send_error(404)
                return
            path, encoding = entry
            kind, _ = mimetypes.guess_type(url, strict=False)
            self.send_response(200)
            if kind:
                self.send_header("Content-Type", kind)
            if encoding:
                self.send_header("Content-Encoding", encoding)
            self.send_header("Content-Length", str(os.path.getsize(path)))
            self.end_headers()
            with open(path, "rb") as infile:
                shutil.copyfileobj(infile, self.wfile)

    return PageOnlyHandler


def make_server(host: str = DEFAULT_HOST, port: int = 0, channel: str = "abs",
                listening: socket.socket | None = None):
    """A RemoteServer on (host, port) whose clients share one virtual bus `channel`; with
    `listening` (from listen()), on that socket instead of a new one.

    Its request handler is replaced by one that serves no file outside the trace page."""
    class Server(RemoteServer):
        def server_bind(self) -> None:
            """HTTPServer.server_bind, on the socket already listening if there is one."""
            if listening is None:
                super().server_bind()
                return
            self.socket.close()
            self.socket = listening
            self.server_address = listening.getsockname()
            self.server_name = socket.getfqdn(self.server_address[0])
            self.server_port = self.server_address[1]

        def server_activate(self) -> None:
            if listening is None:
                super().server_activate()

    server = Server(host=host, port=port, channel=channel, interface="virtual",
                    receive_own_messages=False)
    server.RequestHandlerClass = safe_handler(server.RequestHandlerClass)
    return server


def close_clients(server, reason: str = "hub stopped", timeout: float = CLOSE_TIMEOUT) -> int:
    """Send every websocket client of `server` a close frame (GOING_AWAY, `reason`) and wait
    until their handlers have ended (the client answered) or `timeout` s have passed.

    The number of clients still connected at the end (0: all closed cleanly)."""
    for client in list(server.clients):
        client.running = False  # its sender thread stops forwarding frames
        client.relaying = False  # and the relay stops sending it any
        try:
            client._ws.close(GOING_AWAY, reason)  # python-can-remote's WebSocket: close frame
        except OSError:  # the client is gone already
            pass
    deadline = time.monotonic() + timeout
    while server.clients and time.monotonic() < deadline:
        time.sleep(0.01)
    return len(server.clients)


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m tools.harness.hub", description=__doc__.splitlines()[0])
    p.add_argument("--host", default=DEFAULT_HOST,
                   help="address to bind (default 127.0.0.1; others need a trusted network)")
    p.add_argument("--port", type=int, default=0, help="TCP port (default 0: a free one, printed)")
    p.add_argument("--channel", default="abs", help="name of the virtual bus the clients share")
    args = p.parse_args(argv)
    # the stop signals first: a SIGTERM from the moment the port is known ends the hub cleanly
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        sock = listen(args.host, args.port)
    except (OSError, OverflowError) as exc:  # in use, not an address of this host, port > 65535
        print(f"hub: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr)
        return 2
    # the port first: the nodes start (and import) while the hub loads python-can; they
    # connect at once and are answered when the server runs
    print(f"PORT {sock.getsockname()[1]}", flush=True)
    server = make_server(args.host, args.port, args.channel, listening=sock)
    # a client that vanishes (killed by a fault, or Ctrl-C) is one line, not a traceback
    server.handle_error = lambda request, address: print(
        f"hub: connection from {address[0]}:{address[1]} dropped", file=sys.stderr, flush=True)
    logging.getLogger("can").setLevel(logging.ERROR)  # "bus was not properly shut down"
    default_hook = threading.excepthook

    def quiet_disconnect(args) -> None:  # the server's per-client sender thread
        if issubclass(args.exc_type, (ConnectionError, OSError)):
            print(f"hub: a client went away ({args.exc_type.__name__})", file=sys.stderr, flush=True)
        else:
            default_hook(args)

    threading.excepthook = quiet_disconnect
    # a short poll: server.shutdown() waits for the loop to see it (0.5 s by default)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05},
                              daemon=True)
    thread.start()
    stop.wait()
    server.shutdown()  # no new connections
    left = close_clients(server)
    if left:
        print(f"hub: {left} client(s) did not answer the close frame", file=sys.stderr, flush=True)
    server.server_close()
    return 0


if __name__ == "__main__":
    exit_now(main())  # tools/harness/proc.py: no interpreter teardown after the report

"""Bad clients on the hub (tools/harness/hub.py): a malformed or oversized message is dropped
and its sender disconnected with one line, a client that stops reading is disconnected
instead of stalling the others, and a node's receiver skips what is not a frame
(dbc/bus.py). The clients are written here from the websocket and python-can-remote's
binary protocol, not with the project's own bus code, and a plain python-can RemoteBus
client listens."""
from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import socket
import struct
import threading

import can
import pytest

from dbc.bus import binary_message_problem, close_bus, frame_receiver
from tools.harness import hub as hub_module
from tools.harness.hub import make_server

HEAD = struct.Struct(">BdIBB")  # python-can-remote's binary frame message, written out here
FD, BRS, EXT, RTR = 0x8, 0x10, 0x1, 0x2


def frame(arb: int, data: bytes, flags: int | None = None, dlc: int | None = None) -> bytes:
    """A binary frame message as python-can-remote's protocol lays it out."""
    if flags is None:
        flags = FD | BRS if len(data) > 8 else 0
    return HEAD.pack(1, 0.0, arb, len(data) if dlc is None else dlc, flags) + data


class RawClient:
    """A websocket client written from RFC 6455: handshake, masked frames out, frames in."""

    def __init__(self, port: int, protocol: str = "can.binary+json.v1", rcvbuf: int | None = None):
        self.sock = socket.socket()
        if rcvbuf is not None:  # before connect: the window the hub may fill
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(20)
        self.sock.connect(("127.0.0.1", port))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET /bus/abs HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           f"Sec-WebSocket-Protocol: {protocol}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                          .encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        assert head.startswith(b"HTTP/1.1 101"), head
        self.send_json({"type": "bus_request", "payload": {"config": {}}})  # the protocol's first

    def send(self, payload: bytes, opcode: int = 2) -> None:
        mask = os.urandom(4)
        n = len(payload)
        head = bytes((0x80 | opcode,)) + (bytes((0x80 | n,)) if n < 126 else
                                          bytes((0x80 | 126,)) + struct.pack(">H", n))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def send_json(self, obj) -> None:
        self.send(json.dumps(obj).encode(), opcode=1)

    def closed_by_hub(self) -> bool:
        """Reads until the hub ends the connection (True) or 20 s pass without that (False)."""
        try:
            while self.sock.recv(65536):
                pass
        except socket.timeout:
            return False
        except ConnectionResetError:
            pass
        return True

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def hub():
    server = make_server("127.0.0.1", 0, "abs")
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05},
                              daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        hub_module.close_clients(server, timeout=2.0)
        server.server_close()
        thread.join(timeout=10)


def listener(port: int):
    bus = can.Bus(interface="remote", channel=f"ws://127.0.0.1:{port}/")
    return bus


def shrink_hub_side(server, client: "RawClient") -> None:
    """The hub's send buffer towards `client` made small (no autotuning), so that a client
    that does not read fills it within a short test, not after megabytes."""
    port = client.sock.getsockname()[1]
    peer, = [p for p in server.relay_peers if p._ws.socket.getpeername()[1] == port]
    peer._ws.socket.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    return peer._ws


def until(predicate, timeout: float = 20.0) -> bool:
    """Whether predicate() came true within timeout s (checked every 10 ms)."""
    done = threading.Event()
    deadline = threading.Timer(timeout, done.set)
    deadline.start()
    try:
        while not predicate():
            if done.wait(0.01):
                return predicate()
        return True
    finally:
        deadline.cancel()


def wait_for_peers(server, n: int) -> None:
    """Until n clients have joined the relay (each has been told it is connected)."""
    done = threading.Event()

    def check():
        while not done.wait(0.01):
            if len(getattr(server, "relay_peers", ())) >= n:
                done.set()
    t = threading.Thread(target=check, daemon=True)
    t.start()
    t.join(20)
    assert len(server.relay_peers) >= n


@pytest.mark.parametrize("payload, why", [
    (b"\x01" + bytes(9), "not a whole frame header"),
    (frame(0x100, bytes(100), flags=FD | BRS), "100 data bytes"),
    (frame(0x100, bytes(12)), None),  # a valid FD frame
    (frame(0x100, bytes(12), flags=0), "12 data bytes is no classic CAN length"),
    (frame(0x100, bytes(8), dlc=3), "DLC 3 but 8 data bytes"),
    (frame(0x800, bytes(2)), "identifier 0x800 out of range"),
    (frame(0x20000000, bytes(2), flags=EXT), "out of range"),
    (frame(0x100, b"", flags=RTR, dlc=2), None),
    (frame(0x100, b"\x01", flags=RTR, dlc=1), "remote frame with data"),
    (frame(0x100, bytes(2), flags=0x40), "unknown flags"),
])
def test_the_validator(payload, why):
    problem = binary_message_problem(payload)
    if why is None:
        assert problem is None
    else:
        assert problem is not None and why in problem


@pytest.mark.parametrize("bad", [b"\x01" + bytes(9), frame(0x100, bytes(100), flags=FD | BRS),
                                 frame(0x123, bytes(8), dlc=15),
                                 # these two python-can would carry: only the hub's check stops them
                                 frame(0x800, bytes(2)), frame(0x100, bytes(12), flags=0)],
                         ids=["short header", "100 bytes", "dlc 15", "id 0x800", "classic 12 bytes"])
def test_a_malformed_message_reaches_no_one_and_its_sender_is_disconnected(hub, bad, capfd):
    port = hub.server_port
    rx = listener(port)
    bad_client = RawClient(port)
    good = RawClient(port)
    try:
        wait_for_peers(hub, 3)
        good.send(frame(0x101, b"\x01\x02"))
        bad_client.send(bad)
        assert bad_client.closed_by_hub()
        good.send(frame(0x102, b"\x03"))
        got = [rx.recv(10), rx.recv(10)]
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x101, b"\x01\x02"),
                                                                  (0x102, b"\x03")]
        assert rx.recv(0.2) is None
    finally:
        good.close()
        bad_client.close()
        close_bus(rx)
    err = capfd.readouterr().err
    assert err.count("sent a malformed message") == 1 and "client disconnected" in err


@pytest.mark.parametrize("fields, why", [
    (dict(arbitration_id=0x800, is_extended_id=False), "identifier 0x800 out of range"),
    (dict(arbitration_id=0x800, is_extended_id=True), None),
    (dict(arbitration_id=0x20000000, is_extended_id=True), "out of range"),
    (dict(arbitration_id=0x100, is_extended_id=False, data=bytes(12)), "no classic CAN length"),
    (dict(arbitration_id=0x100, is_extended_id=False, data=bytes(12), is_fd=True), None),
    (dict(arbitration_id=0x100, is_extended_id=False, data=bytes(13), is_fd=True), "no CAN FD length"),
])
def test_the_json_message_validator(fields, why):
    """hub.message_problem, what stands between a JSON client's can.Message (python-can does not
    check it) and the bus: an 11-bit identifier on a standard frame, and a classic frame of at
    most 8 bytes."""
    problem = hub_module.message_problem(can.Message(**({"data": b"\x01"} | fields)))
    if why is None:
        assert problem is None
    else:
        assert problem is not None and why in problem


def test_a_json_client_cannot_send_an_oversized_or_broken_frame(hub, capfd):
    port = hub.server_port
    rx = listener(port)
    client = RawClient(port, protocol="can.json.v1")
    other = RawClient(port, protocol="can.json.v1")
    try:
        wait_for_peers(hub, 3)
        client.send_json({"type": "message", "payload": {"arbitration_id": 0x100,
                                                         "data": list(range(100)), "is_fd": True}})
        assert client.closed_by_hub()
        other.send_json({"type": "message", "payload": {"no_such_field": 1}})
        assert other.closed_by_hub()
        assert rx.recv(0.3) is None
    finally:
        client.close()
        other.close()
        close_bus(rx)
    assert capfd.readouterr().err.count("sent a malformed message") == 2


@pytest.mark.parametrize("bad", [frame(0x123, bytes(8), dlc=15), frame(0x100, bytes(2), flags=0x40)],
                         ids=["dlc 15", "unknown flag"])
def test_a_json_client_s_malformed_binary_frame_reaches_no_one(hub, bad, capfd):
    """A client of the JSON protocol may still send binary frame messages; they pass the same
    check (a DLC that is not the data's length, unknown flags: python-can would carry both)
    and a malformed one disconnects it."""
    port = hub.server_port
    rx = listener(port)
    client = RawClient(port, protocol="can.json.v1")
    try:
        wait_for_peers(hub, 2)
        client.send(frame(0x101, b"\x01\x02"))
        client.send(bad)
        assert client.closed_by_hub()
        got = rx.recv(10)
        assert (got.arbitration_id, bytes(got.data)) == (0x101, b"\x01\x02")
        assert rx.recv(0.3) is None
    finally:
        client.close()
        close_bus(rx)
    assert capfd.readouterr().err.count("sent a malformed message") == 1


def test_a_write_to_a_client_that_has_gone_ends_it_without_raising(hub):
    """A client that resets its connection while the hub writes to it (a bad client the hub
    is closing, or one that crashed): the write neither raises into the relay nor blocks; the
    client is cut off, as the writer thread does for it. (Before: BrokenPipeError out of the
    hub's close frame, a traceback in its log.)"""
    client = RawClient(hub.server_port)
    wait_for_peers(hub, 1)
    peer = shrink_hub_side(hub, client)
    client.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    client.sock.close()  # an RST: the next sends on the hub's side fail
    assert until(lambda: _send_fails(peer))
    peer.send_frames([bytes(20)])
    peer.close(1011, "bad client")
    assert peer.cut_off and peer.closed


def _send_fails(peer) -> bool:
    """One write to `peer`; True once the hub has found the client gone (no exception)."""
    peer.send_frames([bytes(20)])
    return peer.cut_off


def test_a_client_that_never_reads_is_disconnected_and_stalls_no_one(hub, monkeypatch, capfd):
    """A tiny receive window and a small queue bound, so that the stall shows in a short test;
    the relay to the reading client goes on meanwhile, every frame in order."""
    monkeypatch.setattr(hub_module, "SEND_QUEUE_BYTES", 64 * 1024)
    port = hub.server_port
    rx = listener(port)
    stuck = RawClient(port, rcvbuf=1024)  # connects, never reads
    sender = RawClient(port)
    n = 20000
    try:
        wait_for_peers(hub, 3)
        stuck_ws = shrink_hub_side(hub, stuck)
        got = []

        def receive():
            while len(got) < n:
                m = rx.recv(20)
                if m is None:
                    return
                got.append(int.from_bytes(m.data[:4], "big"))
        t = threading.Thread(target=receive)
        t.start()
        for i in range(0, n, 100):
            sender.sock.sendall(b"".join(_masked(frame(0x200, (i + j).to_bytes(4, "big") + bytes(60)))
                                         for j in range(100)))
        t.join(60)
        assert got == list(range(n))
        assert stuck_ws.cut_off  # the queue bound, while the others went on
        assert stuck.closed_by_hub()
    finally:
        stuck.close()
        sender.close()
        close_bus(rx)
    err = capfd.readouterr().err
    assert "disconnected" in err and "does not read" in err


def test_a_client_that_reads_nothing_for_the_stall_time_is_disconnected(hub, monkeypatch, capfd):
    """Below the queue bound, but its socket stays full for SEND_STALL s."""
    monkeypatch.setattr(hub_module, "SEND_STALL", 0.3)
    port = hub.server_port
    stuck = RawClient(port, rcvbuf=1024)
    sender = RawClient(port)
    try:
        wait_for_peers(hub, 2)
        stuck_ws = shrink_hub_side(hub, stuck)
        for i in range(200):
            sender.send(frame(0x200, bytes(64)))
        assert until(lambda: stuck_ws.cut_off)  # without reading anything
        assert stuck.closed_by_hub()
    finally:
        stuck.close()
        sender.close()
    assert "read nothing for 0.3 s" in capfd.readouterr().err


def _masked(payload: bytes) -> bytes:
    mask = os.urandom(4)
    return bytes((0x82, 0x80 | len(payload))) + mask + bytes(b ^ mask[i % 4]
                                                             for i, b in enumerate(payload))


def test_a_nodes_receiver_skips_a_malformed_message_from_another_hub(hub):
    """Defence in depth: a hub that relays anything (upstream's, say) cannot crash a node."""
    port = hub.server_port
    from dbc.bus import open_bus

    bus = open_bus("remote", f"ws://127.0.0.1:{port}/")
    recv = frame_receiver(bus)
    try:
        ws = bus.remote_protocol._ws
        # as if relayed: two messages straight into the node's read buffer
        good = frame(0x101, b"\x05")
        ws._rbuf = (bytes((0x82, 10)) + b"\x01" + bytes(9) + bytes((0x82, len(good))) + good)
        assert recv(1.0) == (0x101, b"\x05")
        assert recv.malformed == 1
    finally:
        close_bus(bus)


def test_bad_clients_on_a_live_run_leave_the_stop_nominal(tmp_path):
    """On the hub of a real `abs-sim run`: a client that never reads is connected from the
    start; after the 240th WHEEL_SPEEDS (t about 1.2 s) one client sends a truncated message
    and another a 100-byte frame. The stop is bit-identical to `simulate` and exit 0 (before:
    every node dropped off the bus, exit 2; and the non-reader could stall the bus)."""
    from tests.test_attacks import _free_port
    from tests.test_system import _cli_start, _finish, _wait_until
    from tools.cli import main

    port = _free_port()
    proc = _cli_start(["run", "--scenario", "paper", "--json", "--hub-port", str(port),
                       "--log", str(tmp_path / "run.log")], tmp_path)
    clients = []
    try:
        work = _wait_until(lambda: list(tmp_path.glob("abs-run-*")), 60, "the work directory")[0]
        _wait_until(lambda: (work / "go").exists(), 60, "the start of the run")
        clients.append(RawClient(port, rcvbuf=1024))  # never reads
        rx = can.Bus(interface="remote", channel=f"ws://127.0.0.1:{port}/")
        try:
            seen = 0
            while seen < 240:
                m = rx.recv(30)
                assert m is not None, "the run's frames did not arrive"
                seen += m.arbitration_id == 0x100  # WHEEL_SPEEDS
            for bad in (b"\x01" + bytes(9), frame(0x300, bytes(100), flags=FD | BRS)):
                c = RawClient(port)
                clients.append(c)
                c.send(bad)
        finally:
            close_bus(rx)
    finally:
        done = _finish(proc)
        for c in clients:
            c.close()
    assert done.rc == 0, done.err
    r = json.loads(done.out)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["simulate", "--scenario", "paper", "--json"]) == 0
    assert r["stopping_distance_m"] == json.loads(out.getvalue())["stopping_distance_m"]
    assert r["failsafe_entries"] == 0 and r["plant_fallback_periods"] == 0

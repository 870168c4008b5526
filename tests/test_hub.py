"""The hub's web page: the trace page's own files and the websocket, nothing else; its end.

python-can-remote 0.3.0 joins its web/ folder with the raw request path, so a
path with `..` reads any file the user can (docs/RELIABILITY.md). The hub of
tools/harness/hub.py serves from a fixed list of the page's files. When it stops it
sends its websocket clients a close frame (status 1001): a logger attached
to it sees the hub end, not a broken connection.
"""
from __future__ import annotations

import http.client
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import can_remote
import pytest

from can_remote.websocket import WebsocketClosed

from tools.harness.hub import GOING_AWAY, close_clients, make_server

ROOT = Path(__file__).resolve().parents[1]

WEB = os.path.join(os.path.dirname(can_remote.__file__), "web")


@pytest.fixture
def hub():
    server = make_server("127.0.0.1", 0, "test-hub")
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


def _get(port: int, path: str) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.request("GET", path)  # sent as given: http.client does not normalise `..`
        resp = conn.getresponse()
        return resp.status, resp.read()
    finally:
        conn.close()


@pytest.fixture
def secret(tmp_path):
    path = tmp_path / "secret.txt"
    path.write_text("not for the web page\n")
    return path


def _traversals(target: str) -> list[str]:
    rel = os.path.relpath(target, WEB).replace(os.sep, "/")  # ../../../..<target>
    return [
        "/" + rel,
        "/assets/../" + rel,
        "/" + rel.replace("..", "%2e%2e"),
        "/" + rel.replace("/", "%2f"),
        "//" + target.lstrip("/"),
        "/" + rel + "?x=1",
    ]


def test_traversal_requests_get_no_file(hub, secret):
    port = hub.server_port
    for path in _traversals(str(secret)) + ["/../../etc/hostname",
                                            "/../../../../../../../../etc/hostname"]:
        status, body = _get(port, path)
        assert status == 404, path
        assert b"not for the web page" not in body, path


def test_upstream_handler_has_the_defect_our_hub_closes(secret):
    """The defect as reported upstream: python-can-remote's own handler serves the file."""
    from can_remote import RemoteServer

    server = RemoteServer(host="127.0.0.1", port=0, channel="test-upstream", interface="virtual")
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        status, body = _get(server.server_port, _traversals(str(secret))[0])
    finally:
        server.shutdown()
        server.server_close()
    if status != 200:
        pytest.skip(f"this python-can-remote no longer serves files outside web/ ({status})")
    assert b"not for the web page" in body


def test_trace_page_is_still_served(hub):
    port = hub.server_port
    status, body = _get(port, "/")
    assert status == 200 and b"<html" in body.lower()
    with open(os.path.join(WEB, "index.html"), "rb") as f:
        assert body == f.read()
    status, body = _get(port, "/assets/bundle.js")  # the .gz file, served compressed
    assert status == 200 and body[:2] == b"\x1f\x8b"
    assert _get(port, "/assets/nothing-here.js")[0] == 404


def test_websocket_clients_still_share_the_bus(hub):
    url = f"ws://127.0.0.1:{hub.server_port}/"
    with can.Bus(url, interface="remote") as a, can.Bus(url, interface="remote") as b:
        a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
        msg = b.recv(timeout=10)
    assert msg is not None and msg.arbitration_id == 0x123 and bytes(msg.data) == b"\x01\x02"


FRAMES = [(0x123, b"\x01\x02"), (0x80000000 | 0x1ABCDE, b"\x05" * 8), (0x40000000 | 0x7FF, b""),
          (0x0A5, bytes(range(20))), (0x10, b"")]  # 11-bit, 29-bit, remote, CAN FD, empty


def test_remote_payload_is_upstreams_message_bytes():
    """dbc.bus.remote_payload(cid, data) is what python-can-remote's client sends for
    bus.send(message(cid, data)), byte for byte."""
    from can_remote.protocol import RemoteProtocolBase

    from dbc.bus import message, remote_payload

    class Capture:
        def send(self, obj):
            self.sent = bytes(obj)

    proto = RemoteProtocolBase.__new__(RemoteProtocolBase)
    proto._ws, proto._use_binary = Capture(), True
    for cid, data in FRAMES:
        proto.send_msg(message(cid, data))
        assert remote_payload(cid, data) == proto._ws.sent


def test_frames_sent_together_reach_every_other_client_in_order(hub):
    """send_frames (one write) through the hub's batched relay: every other client gets every
    frame, in order, as python-can Messages (the logger) or as (can_id, payload) through
    frame_receiver (the nodes), with the hub's time stamped; nothing comes back to the sender."""
    from dbc.bus import can_id, close_bus, frame_receiver, open_bus, send_frames

    url = f"ws://127.0.0.1:{hub.server_port}/"
    a, b, c = (open_bus("remote", url) for _ in range(3))
    try:
        deadline = time.monotonic() + 10
        while len(getattr(hub, "relay_peers", ())) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        t0 = time.time()
        for _ in range(3):
            send_frames(a, FRAMES)
        got_b = [frame_receiver(b)(10) for _ in range(3 * len(FRAMES))]
        msgs = [c.recv(timeout=10) for _ in range(3 * len(FRAMES))]
        assert got_b == FRAMES * 3
        assert [(can_id(m), bytes(m.data)) for m in msgs] == FRAMES * 3
        assert all(m.timestamp >= t0 for m in msgs)
        assert [m.is_fd for m in msgs[:5]] == [False, False, False, True, False]
        assert frame_receiver(a)(0.2) is None  # receive_own_messages off
    finally:
        for bus in (a, b, c):
            close_bus(bus)


def test_close_clients_sends_a_close_frame(hub):
    """A client of the hub gets the close frame (status 1001 and the reason) from recv."""
    url = f"ws://127.0.0.1:{hub.server_port}/"
    bus = can.Bus(url, interface="remote")
    try:
        deadline = time.monotonic() + 10
        while not hub.clients and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(hub.clients) == 1
        left = []  # close_clients waits for the answer, which the client gives in recv
        # a generous wait: the point is that the client answers, not how fast on a loaded machine
        closer = threading.Thread(target=lambda: left.append(close_clients(hub, "test over",
                                                                           timeout=60)))
        closer.start()
        with pytest.raises(WebsocketClosed) as exc:
            bus.recv(timeout=60)
        closer.join(timeout=60)
        assert (exc.value.code, exc.value.reason) == (GOING_AWAY, "test over")
        assert left == [0]  # the client answered: none left
    finally:
        can.BusABC.shutdown(bus)  # the transport is closed; python-can's bookkeeping only


def _start(args: list[str], **kw) -> subprocess.Popen:
    """`python -m ARGS` in a session of its own (ended by PID in the test's finally)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, **kw)


def _wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


@pytest.fixture(scope="module")
def hub_stopped_under_loggers(tmp_path_factory):
    """A hub (python -m tools.harness.hub) with python-can's can.logger and our tools.harness.logger attached,
    one frame sent through it, then the hub stopped by SIGTERM: {name: (status, stdout,
    stderr)} of the three processes and the two logs."""
    tmp = tmp_path_factory.mktemp("hub-end")
    procs: dict[str, subprocess.Popen] = {}
    try:
        procs["hub"] = hub = _start(["tools.harness.hub", "--host", "127.0.0.1", "--port", "0"])
        line = hub.stdout.readline()
        assert line.startswith("PORT "), line
        url = f"ws://127.0.0.1:{int(line.split()[1])}/"
        procs["can.logger"] = _start(["can.logger", "-i", "remote", "-c", url,
                                      "-f", str(tmp / "can.log")])
        procs["tools.harness.logger"] = _start(["tools.harness.logger", "-i", "remote", "-c", url,
                                        "--log", str(tmp / "tools.log"),
                                        "--ready", str(tmp / "ready")])
        _wait_for(lambda: (tmp / "ready").exists(), 30, "tools.harness.logger to open its bus")
        first = procs["can.logger"].stdout.readline()  # "Connected to RemoteBus: ..."
        assert first.startswith("Connected to"), first
        with can.Bus(url, interface="remote") as bus:
            bus.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
            time.sleep(0.5)  # for the frame to reach both loggers (they exit on the close anyway)
            os.kill(hub.pid, signal.SIGTERM)  # the hub alone, by its PID
            with pytest.raises(WebsocketClosed):
                while True:
                    bus.recv(timeout=10)
            can.BusABC.shutdown(bus)
        out = {}
        for name, proc in procs.items():
            stdout, stderr = proc.communicate(timeout=30)
            out[name] = (proc.returncode, stdout, stderr)
        return out, tmp
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
            proc.wait()


def test_hub_ends_cleanly_on_sigterm(hub_stopped_under_loggers):
    out, _ = hub_stopped_under_loggers
    status, _, err = out["hub"]
    assert status == 0 and "Traceback" not in err, err
    assert "did not answer" not in err


def test_our_logger_ends_with_one_line_and_keeps_the_frames(hub_stopped_under_loggers):
    out, tmp = hub_stopped_under_loggers
    status, _, err = out["tools.harness.logger"]
    assert status == 0, err
    assert err.strip().splitlines() == [
        f"logger: the hub closed the bus (websocket status 1001); 1 frames in {tmp / 'tools.log'}"]
    assert "123#0102" in (tmp / "tools.log").read_text()


def test_can_logger_exits_on_the_hub_s_close_frame(hub_stopped_under_loggers):
    """python-can's can.logger ends when the hub does, told by a close frame (1001), not by a
    connection that broke (1006 "Socket closed unexpectedly", the hub's end before)."""
    out, tmp = hub_stopped_under_loggers
    _, _, err = out["can.logger"]
    assert "Status: 1001, reason: hub stopped" in err, err
    assert "1006" not in err
    assert "123#0102" in (tmp / "can.log").read_text()


@pytest.mark.xfail(strict=True, reason="python-can-remote 0.3.0: RemoteBus.recv raises "
                   "WebsocketClosed on the server's close frame and can.logger catches only "
                   "KeyboardInterrupt (then RemoteBus.shutdown selects on the closed socket)")
def test_can_logger_ends_without_a_traceback(hub_stopped_under_loggers):
    out, _ = hub_stopped_under_loggers
    assert "Traceback" not in out["can.logger"][2]

"""The embedded bus: a python-can-remote server hosting a `virtual` bus, on loopback.

    python -m tools.hub [--host 127.0.0.1] [--port 0] [--channel abs]

prints "PORT <n>" on stdout once it listens, then serves until SIGTERM.
It binds 127.0.0.1 unless --host says otherwise (docs/ARCHITECTURE.md warns
against other addresses: the hub has no authentication).
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

DEFAULT_HOST = "127.0.0.1"


def make_server(host: str = DEFAULT_HOST, port: int = 0, channel: str = "abs"):
    """A RemoteServer on (host, port) whose clients share one virtual bus `channel`."""
    from can_remote import RemoteServer

    return RemoteServer(host=host, port=port, channel=channel, interface="virtual",
                        receive_own_messages=False)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.hub", description=__doc__.splitlines()[0])
    p.add_argument("--host", default=DEFAULT_HOST)
    p.add_argument("--port", type=int, default=0)
    p.add_argument("--channel", default="abs")
    args = p.parse_args(argv)
    try:
        server = make_server(args.host, args.port, args.channel)
    except (OSError, OverflowError) as exc:  # in use, not an address of this host, port > 65535
        print(f"hub: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr)
        return 2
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
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    print(f"PORT {server.server_port}", flush=True)
    stop.wait()
    server.shutdown()
    server.server_close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

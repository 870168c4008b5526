"""python-can-remote (the embedded hub's websocket bus), imported without the system's CA store.

At import, python-can-remote's client builds ssl.create_default_context()
(about 0.1 s of every node's and the hub's start: it loads the CA store) and
then turns all verification off (check_hostname False, CERT_NONE), so those
certificates are never used. This module imports it once with that context
replaced by a plain TLS client context, given the same settings; the rest of
the project takes python-can-remote's names from here, so this import is the
first (python-can's "remote" interface then finds can_remote.client loaded).
"""
from __future__ import annotations

import os
import ssl

_default_context = ssl.create_default_context
ssl.create_default_context = lambda *args, **kw: ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
try:
    import can_remote
    import can_remote.client  # noqa: F401 - python-can's "remote" interface
    from can_remote import RemoteServer, websocket
    from can_remote.protocol import (BINARY_MSG_STRUCT, IS_BRS, IS_ERROR_FRAME, IS_ESI,
                                     IS_EXTENDED_ID, IS_FD, IS_REMOTE_FRAME, RemoteError)
    from can_remote.server import RemoteServerProtocol
    from can_remote.websocket import WebsocketClosed, get_accept_key
finally:
    ssl.create_default_context = _default_context

#: The folder of python-can-remote's trace page (tools/harness/hub.py serves its files).
WEB_DIR = os.path.join(os.path.dirname(can_remote.__file__), "web")

__all__ = ["BINARY_MSG_STRUCT", "IS_BRS", "IS_ERROR_FRAME", "IS_ESI", "IS_EXTENDED_ID", "IS_FD",
           "IS_REMOTE_FRAME", "RemoteError", "RemoteServer", "RemoteServerProtocol", "WEB_DIR",
           "WebsocketClosed", "get_accept_key", "websocket"]

"""The HTTP server: cheroot, which streams request bodies to the app instead of storing them.

Why not a buffering server: waitress reads a whole request body (into the system temp
folder past 512 KiB) before the app sees the headers, so an unauthenticated or over-size
upload cost disk before it could be refused, and every upload was stored twice. With
cheroot the app reads ``wsgi.input`` straight from the socket: the token check and the
size check answer from the headers, and a file part is written once, into the data dir's
own temp folder (``web.uploads.UploadRequest``).

A response sent while part of the body is unread closes the connection instead of
reading the rest (cheroot would otherwise drain it to keep the connection alive). The
close lingers briefly, discarding what still arrives, so the client sees the answer
rather than a reset. Errors cheroot answers itself (malformed request line, body over
the server's limit) come in the API's JSON error shape.
"""

from __future__ import annotations

import json
import socket
import time
from typing import Any

from cheroot.server import HTTPConnection, HTTPRequest
from cheroot.wsgi import Gateway_10, Server

from .errors import CODES, human_size

# After answering a request whose body was not read: how long to keep discarding what the
# client still sends, so it can read the answer before the socket closes (memory only).
LINGER_S = 2.0
LINGER_MAX_BYTES = 64 << 20
_CHUNK = 64 << 10
_CONTINUE = b" 100 Continue\r\n\r\n"


class _HoldContinue:
    """Stands in for the connection's output while headers are read: keeps back the
    "100 Continue" cheroot would send at once, so it goes out only if the app reads."""

    def __init__(self, wfile: Any):
        self.wfile, self.held = wfile, None

    def write(self, data: bytes) -> Any:
        if data.startswith(b"HTTP/") and data.endswith(_CONTINUE):
            self.held = data
            return len(data)
        return self.wfile.write(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.wfile, name)


class _ContinueOnRead:
    """``wsgi.input`` that sends the held "100 Continue" when the app first touches it."""

    def __init__(self, rfile: Any, send: Any):
        self._rfile, self._send = rfile, send

    def __getattr__(self, name: str) -> Any:
        if self._send is not None:
            send, self._send = self._send, None
            send()
        return getattr(self._rfile, name)

    def __iter__(self) -> Any:
        return iter(self.__getattr__("__iter__")())


def _unread_body(req: HTTPRequest) -> bool:
    rfile = getattr(req, "rfile", None)
    if rfile is None:
        return False
    if req.chunked_read:
        return not getattr(rfile, "closed", True)
    return getattr(rfile, "remaining", 0) > 0


class LaneRequest(HTTPRequest):
    """cheroot's request, closing instead of draining an unread body, errors as JSON, and
    "100 Continue" only once the app reads the body (a 401 or 413 goes out instead of it,
    so a client that waits for it never sends the body at all)."""

    held_continue: bytes | None = None

    def read_request_headers(self) -> Any:
        real = self.conn.wfile
        self.conn.wfile = hold = _HoldContinue(real)
        try:
            return super().read_request_headers()
        finally:
            self.conn.wfile = real
            self.held_continue = hold.held

    def send_headers(self) -> None:
        if _unread_body(self):
            self.close_connection = True
            self.conn.unread_body = True
        super().send_headers()

    def simple_response(self, status: Any, msg: Any = "") -> None:
        status = str(status)
        code = int(status[:3])
        message = msg.decode("latin-1") if isinstance(msg, bytes) else str(msg or status[4:])
        if code == 413:
            limit = getattr(self.server, "upload_limit_bytes", None)
            message = "the upload is larger than the limit" + (f" of {human_size(limit)}" if limit else "")
        body = json.dumps({"error": {"code": CODES.get(code, "bad_request"), "message": message}}).encode()
        self.close_connection = True
        head = (f"{self.server.protocol} {status}\r\nContent-Type: application/json\r\n"
                f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n").encode("latin-1")
        try:
            self.conn.wfile.write(head + body)
        except OSError:
            pass  # the client is gone
        if _unread_body(self) or code in (408, 413):
            self.conn.unread_body = True


class LaneGateway(Gateway_10):
    def get_environ(self) -> dict:
        env = super().get_environ()
        held = getattr(self.req, "held_continue", None)
        if held:
            wfile = self.req.conn.wfile
            env["wsgi.input"] = _ContinueOnRead(env["wsgi.input"], lambda: wfile.write(held))
        return env


class LaneConnection(HTTPConnection):
    RequestHandlerClass = LaneRequest
    unread_body = False

    def close(self) -> None:
        if self.unread_body:
            try:
                self.wfile.flush()
            except OSError:
                pass
            linger(self.socket)
        super().close()


def linger(sock: socket.socket) -> None:
    """Half-close ``sock`` and discard incoming bytes for a moment (bounded in time and bytes)."""
    try:
        sock.shutdown(socket.SHUT_WR)
        deadline = time.monotonic() + LINGER_S
        discarded = 0
        while discarded < LINGER_MAX_BYTES:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            sock.settimeout(left)
            chunk = sock.recv(_CHUNK)
            if not chunk:
                break
            discarded += len(chunk)
    except OSError:
        pass


def make_server(app: Any, *, host: str, port: int, threads: int, max_body_bytes: int,
                upload_limit_bytes: int) -> Server:
    """Return a bound (not yet serving) cheroot server for ``app``; ``.bind_addr`` has the port."""
    server = Server((host, port), app, numthreads=threads, server_name="lane", timeout=30)
    server.ConnectionClass = LaneConnection
    server.gateway = LaneGateway
    server.max_request_body_size = max_body_bytes
    server.upload_limit_bytes = upload_limit_bytes
    server.prepare()
    return server

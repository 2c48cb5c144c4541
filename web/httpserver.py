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
rather than a reset (in one background thread: the request threads are free at once).
Errors cheroot answers itself (malformed request line, body over
the server's limit) come in the API's JSON error shape.
"""

from __future__ import annotations

import json
import queue
import selectors
import socket
import threading
import time
from typing import Any

from cheroot.server import HTTPConnection, HTTPRequest
from cheroot.wsgi import Gateway_10, Server

from .errors import CODES, human_size

# After answering a request whose body was not read: how long to keep discarding what the
# client still sends, so it can read the answer before the socket closes (memory only).
LINGER_S = 5.0
LINGER_MAX_BYTES = 64 << 20
# Sockets lingering at once, at most; more are closed at once.
LINGER_MAX_SOCKETS = 256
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
        if not self.unread_body:
            super().close()
            return
        try:
            self.wfile.flush()
        except OSError:
            pass
        linger(self.socket)
        # not cheroot's close: its shutdown(SHUT_RDWR) would end the linger with a reset
        self.rfile.close()
        self.socket.close()


class _Lingerer(threading.Thread):
    """One thread for every lingering socket: discards what still arrives until the client
    closes, ``LINGER_S`` passes or ``LINGER_MAX_BYTES`` came, then closes. The server's
    request threads are free as soon as they answered."""

    def __init__(self) -> None:
        super().__init__(name="linger", daemon=True)
        self.incoming: queue.SimpleQueue = queue.SimpleQueue()
        self.selector = selectors.DefaultSelector()
        self.count = 0

    def add(self, sock: socket.socket) -> None:
        if self.count >= LINGER_MAX_SOCKETS:
            sock.close()  # a flood: no more waiting for anyone's client to read
            return
        self.count += 1
        self.incoming.put(sock)

    def _drop(self, sock: socket.socket) -> None:
        self.selector.unregister(sock)
        sock.close()
        self.count -= 1

    def run(self) -> None:
        while True:
            while not self.incoming.empty():
                sock = self.incoming.get()
                sock.setblocking(False)
                self.selector.register(sock, selectors.EVENT_READ, [time.monotonic() + LINGER_S, 0])
            for key, _ in self.selector.select(timeout=0.1):
                try:
                    chunk = key.fileobj.recv(_CHUNK)
                except OSError:
                    chunk = b""
                key.data[1] += len(chunk)
                if not chunk or key.data[1] >= LINGER_MAX_BYTES:
                    self._drop(key.fileobj)
            now = time.monotonic()
            for key in list(self.selector.get_map().values()):
                if key.data[0] < now:
                    self._drop(key.fileobj)


_LINGERER: _Lingerer | None = None
_LINGERER_LOCK = threading.Lock()


def linger(sock: socket.socket) -> None:
    """Half-close ``sock`` and let the linger thread discard what still arrives, then close."""
    global _LINGERER
    try:
        sock.shutdown(socket.SHUT_WR)
        kept = sock.dup()  # the connection outlives cheroot's close of its own descriptor
    except OSError:
        return
    with _LINGERER_LOCK:
        if _LINGERER is None:
            _LINGERER = _Lingerer()
            _LINGERER.start()
    _LINGERER.add(kept)


def make_server(app: Any, *, host: str, port: int, threads: int, max_body_bytes: int,
                upload_limit_bytes: int) -> Server:
    """Return a bound (not yet serving) cheroot server for ``app``; ``.bind_addr`` has the port."""
    # a listen backlog of 128 (cheroot: 5): a burst of connections waits instead of being reset
    server = Server((host, port), app, numthreads=threads, server_name="lane", timeout=30, request_queue_size=128)
    server.ConnectionClass = LaneConnection
    server.gateway = LaneGateway
    server.max_request_body_size = max_body_bytes
    server.upload_limit_bytes = upload_limit_bytes
    server.prepare()
    return server

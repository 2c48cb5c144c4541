"""``python app.py``: waitress for the web app plus a supervised worker process.

The worker (``python -m web.worker``) runs in its own session so a terminal's Ctrl-C
reaches only this process; this process then stops the web server and sends the worker
SIGTERM, which interrupts running jobs and puts them back in the queue (they resume on
the next start). A worker that dies on its own is started again.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from flask import Flask
from waitress import create_server
from waitress.channel import HTTPChannel
from waitress.task import ErrorTask

from .errors import CODES, human_size
from .settings import BY_NAME, SETTINGS

log = logging.getLogger("lane.runner")

ROOT = Path(__file__).resolve().parent.parent
# A worker told to stop gets this long to hand its jobs back before it is killed, s.
WORKER_STOP_TIMEOUT_S = 20.0
# Restart delays for a worker that keeps dying, s (doubling up to the cap).
RESTART_DELAY_S, RESTART_DELAY_MAX_S = 1.0, 30.0
# Settings the worker never needs; kept off its command line (visible in ps).
PRIVATE_SETTINGS = {"API_TOKEN", "WORKER_TOKEN"}


class WorkerSupervisor(threading.Thread):
    """Start the worker process, restart it when it dies, stop it on request."""

    def __init__(self, settings: Mapping[str, Any]):
        super().__init__(name="worker-supervisor", daemon=True)
        shared = {k: v for k, v in settings.items() if k in BY_NAME and k not in PRIVATE_SETTINGS}
        self.command = [sys.executable, "-m", "web.worker", "--settings-json", json.dumps(shared)]
        self.stopping = threading.Event()
        self.lock = threading.Lock()
        self.proc: subprocess.Popen | None = None

    def _spawn(self) -> None:
        with self.lock:
            if self.stopping.is_set():
                return
            # own session: Ctrl-C in the terminal goes to us only, we stop the worker ourselves
            self.proc = subprocess.Popen(self.command, cwd=ROOT, start_new_session=True)
            log.info("worker process %d started", self.proc.pid)

    def run(self) -> None:
        delay = RESTART_DELAY_S
        self._spawn()
        while not self.stopping.is_set():
            proc = self.proc
            if proc is None:
                return
            try:
                code = proc.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                continue
            if self.stopping.is_set():
                return
            log.error("worker process %d exited with status %s; restarting in %.0f s", proc.pid, code, delay)
            if self.stopping.wait(delay):
                return
            delay = min(delay * 2, RESTART_DELAY_MAX_S)
            self._spawn()

    def stop(self) -> None:
        with self.lock:
            self.stopping.set()
            proc = self.proc
        if proc is None or proc.poll() is not None:
            return
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=WORKER_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            log.error("worker process %d did not stop; killing its process group", proc.pid)
            os.killpg(proc.pid, signal.SIGKILL)  # its own group: only the worker and its children
            proc.wait(timeout=5)
        log.info("worker process %d stopped", proc.pid)


class JsonErrorTask(ErrorTask):
    """waitress's own error answers (a body over its size limit, a malformed request) in the
    API's one error shape, so no client ever gets text or HTML from the server."""

    def execute(self) -> None:
        error = self.request.error
        code = CODES.get(error.code, "bad_request")
        message = str(error.body).strip() or error.reason
        if error.code == 413:
            limit = getattr(self.channel.server, "upload_limit_bytes", None)
            message = ("the upload is larger than the limit" +
                       (f" of {human_size(limit)}" if limit else ""))
        body = json.dumps({"error": {"code": code, "message": message}}).encode()
        self.status = f"{error.code} {error.reason}"
        self.response_headers.append(("Content-Type", "application/json"))
        self.set_close_on_finish()
        self.content_length = len(body)
        self.write(body)


class JsonErrorChannel(HTTPChannel):
    error_task_class = JsonErrorTask


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def serve(app: Flask, *, with_worker: bool = True) -> int:
    """Serve ``app`` with waitress and run a worker beside it until SIGINT/SIGTERM."""
    cfg = app.config
    server = create_server(
        app, host=cfg["HOST"], port=cfg["PORT"], threads=cfg["THREADS"], ident="lane",
        # a bit above Flask's own limit, so Flask answers an over-size upload with JSON
        max_request_body_size=cfg["MAX_CONTENT_LENGTH"] + (1 << 20),
        clear_untrusted_proxy_headers=True,
    )
    server.channel_class = JsonErrorChannel  # one listening socket: a plain TcpWSGIServer
    server.upload_limit_bytes = cfg["MAX_UPLOAD_BYTES"]  # for JsonErrorTask's message
    supervisor = WorkerSupervisor(cfg) if with_worker else None
    signal.signal(signal.SIGTERM, _raise_interrupt)
    signal.signal(signal.SIGINT, _raise_interrupt)
    try:
        if supervisor is not None:
            supervisor.start()
        # the line tests and people wait for: the port is real even when 0 was asked for
        print(f"lane: serving on http://{cfg['HOST']}:{server.effective_port} "
              f"(data in {cfg['DATA_DIR']})", flush=True)
        server.run()
    except KeyboardInterrupt as exc:
        log.info("stopping (%s)", exc or "SIGINT")
    finally:
        # ignore further signals while we shut down: a second Ctrl-C must not skip the cleanup
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        server.close()
        if supervisor is not None:
            supervisor.stop()
    print("lane: stopped", flush=True)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python app.py",
        description="Serve the lane web app and run its workers. Every flag also reads LANE_<NAME> "
                    "from the environment and <data dir>/config.json; flags win.")
    for s in SETTINGS:
        if s.flag:
            default = s.default if s.default not in (None, "") else "none"
            parser.add_argument(s.flag, dest=s.name, metavar=s.name.split("_")[-1],
                                help=f"{s.help} (LANE_{s.name}, default {default})")
    parser.add_argument("--no-worker", action="store_true",
                        help="serve only; run workers elsewhere with `python -m web.worker`")
    return parser


def main(argv: list[str] | None, create_app: Callable[..., Flask]) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(process)d %(name)s %(levelname)s %(message)s")
    overrides = {s.name: getattr(args, s.name) for s in SETTINGS if s.flag and getattr(args, s.name) is not None}
    try:
        app = create_app(overrides)
    except ValueError as exc:  # a bad flag, variable or config file: one line, no traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return serve(app, with_worker=not args.no_worker)

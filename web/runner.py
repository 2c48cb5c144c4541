"""``python app.py``: the web app (cheroot) plus a supervised worker process.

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
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from flask import Flask

from .httpserver import make_server
from .lifetime import EXIT_LOCKED, DataDirBusy, DataDirLock, die_with, lease_owner
from .settings import BY_NAME, SETTINGS

log = logging.getLogger("lane.runner")

ROOT = Path(__file__).resolve().parent.parent
# A worker told to stop gets this long to hand its jobs back before it is killed, s.
WORKER_STOP_TIMEOUT_S = 20.0
# Restart delays for a worker that keeps dying, s (doubling up to the cap).
RESTART_DELAY_S, RESTART_DELAY_MAX_S = 1.0, 30.0
# A worker that ran this long before dying is restarted after the first delay again, s.
HEALTHY_RUN_S = 60.0
# Settings the worker never needs; kept off its command line (visible in ps).
PRIVATE_SETTINGS = {"API_TOKEN", "WORKER_TOKEN"}


class WorkerSupervisor(threading.Thread):
    """Start the worker process, restart it when it dies, stop it on request.

    The worker gets a parent-death signal (``web.lifetime``): it never outlives this
    process. With the embedded queue this process holds the data dir's lock and hands it to
    the worker. A worker that exits on its own has its running jobs handed back to the
    queue at once (their lease names it), not a lease period later.
    """

    def __init__(self, settings: Mapping[str, Any], services: Any = None):
        super().__init__(name="worker-supervisor", daemon=True)
        shared = {k: v for k, v in settings.items() if k in BY_NAME and k not in PRIVATE_SETTINGS}
        self.command = [sys.executable, "-m", "web.worker", "--settings-json", json.dumps(shared)]
        self.settings = settings
        self.services = services
        self.data_lock: DataDirLock | None = None
        self.stopping = threading.Event()
        self.lock = threading.Lock()
        self.proc: subprocess.Popen | None = None

    def take_data_dir(self) -> None:
        """Take the data dir's consumer lock (embedded queue only); raises ``DataDirBusy``."""
        if not self.settings["QUEUE"]:
            self.data_lock = DataDirLock.acquire(self.settings["DATA_DIR"], what="app")

    def _spawn(self) -> None:
        with self.lock:
            if self.stopping.is_set():
                return
            command, fds = self.command, ()
            if self.data_lock is not None:
                command, fds = [*command, "--lock-fd", str(self.data_lock.fd)], (self.data_lock.fd,)
            # own session: Ctrl-C in the terminal goes to us only, we stop the worker ourselves;
            # parent-death signal: a SIGKILL of this process still stops the worker
            self.proc = subprocess.Popen(command, cwd=ROOT, start_new_session=True, pass_fds=fds,
                                         preexec_fn=die_with(os.getpid()))
            if self.data_lock is not None:
                self.data_lock.note_holder(self.proc.pid, f"python app.py (pid {os.getpid()}), its worker")
            log.info("worker process %d started", self.proc.pid)

    def _hand_back_jobs(self, pid: int) -> None:
        """Requeue the running jobs of the dead worker ``pid`` (the lease stays as the fallback)."""
        if self.services is None:
            return
        try:
            requeued, failed = self.services.store.requeue_owned(lease_owner(pid))
            for job_id in requeued:
                log.warning("job %s: its worker died; queued again", job_id)
                self.services.queue.enqueue(job_id)
            for job_id in failed:
                log.error("job %s: its worker died twice; marked failed", job_id)
        except Exception:  # the lease recovers them later
            log.exception("could not hand back the jobs of worker %d", pid)

    def run(self) -> None:
        delay = RESTART_DELAY_S
        self._spawn()
        while not self.stopping.is_set():
            proc = self.proc
            if proc is None:
                return
            started = time.monotonic()
            code = _wait(proc, self.stopping)
            if code is None or self.stopping.is_set():
                return
            self._hand_back_jobs(proc.pid)
            if code == EXIT_LOCKED:
                log.error("worker process %d found the data dir taken; not restarting it", proc.pid)
                return
            if time.monotonic() - started > HEALTHY_RUN_S:
                delay = RESTART_DELAY_S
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
        if self.data_lock is not None:
            self.data_lock.release()


def _wait(proc: subprocess.Popen, stopping: threading.Event) -> int | None:
    """Wait for ``proc`` to exit; None when asked to stop first."""
    while not stopping.is_set():
        try:
            return proc.wait(timeout=0.2)
        except subprocess.TimeoutExpired:
            continue
    return None


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def serve(app: Flask, *, with_worker: bool = True) -> int:
    """Serve ``app`` (cheroot, see ``web.httpserver``) with a worker beside it until SIGINT/SIGTERM."""
    cfg = app.config
    supervisor = WorkerSupervisor(cfg, app.extensions.get("lane")) if with_worker else None
    if supervisor is not None:
        try:
            supervisor.take_data_dir()
        except DataDirBusy as exc:
            print(f"error: {exc}", file=sys.stderr, flush=True)
            return 2
    server = make_server(
        app, host=cfg["HOST"], port=cfg["PORT"], threads=cfg["THREADS"],
        # a bit above Flask's own limit, so Flask answers an over-size upload with JSON
        max_body_bytes=cfg["MAX_CONTENT_LENGTH"] + (1 << 20), upload_limit_bytes=cfg["MAX_UPLOAD_BYTES"])
    signal.signal(signal.SIGTERM, _raise_interrupt)
    signal.signal(signal.SIGINT, _raise_interrupt)
    try:
        if supervisor is not None:
            supervisor.start()
        # the line tests and people wait for: the port is real even when 0 was asked for
        print(f"lane: serving on http://{cfg['HOST']}:{server.bind_addr[1]} "
              f"(data in {cfg['DATA_DIR']})", flush=True)
        server.serve()
    except KeyboardInterrupt as exc:
        log.info("stopping (%s)", exc or "SIGINT")
    finally:
        # ignore further signals while we shut down: a second Ctrl-C must not skip the cleanup
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        server.stop()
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

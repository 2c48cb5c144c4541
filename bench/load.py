"""Load (issue 11): 200 short jobs queued at once, 2 workers, Redis queue, PostgreSQL store.

Usage::

    .venv/bin/python bench/load.py [--jobs 200] [--workers 2] [--pollers 4] [--mode remote|shared]

Starts the web app (``app.py --no-worker``, ``MAX_QUEUED`` raised above ``--jobs``) and the
workers as in ``bench/bench_scaling.py`` (remote: each worker its own data dir, files over
HTTP), uploads ``--jobs`` copies of a 1 s 160x120 clip from 4 threads while ``--pollers``
threads poll random unfinished jobs, and prints: all done?, any job run twice (attempts,
and overlapping runs in the worker logs)?, any 5xx?, polling latency p50/p99 (the bar:
p99 < 150 ms). A timing script, not a test (``tests/test_load.py`` is the CI sibling).
"""

from __future__ import annotations

import argparse
import secrets
import subprocess
import sys
import tempfile
from contextlib import ExitStack
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench_scaling import REDIS, free_port, postgres_db, spawn, stop, wait_workers  # noqa: E402

from lane.io.video import ffmpeg_exe  # noqa: E402
from tests.loadgen import drive_load, overlapping_runs  # noqa: E402

P99_BAR_MS = 150.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--pollers", type=int, default=4)
    ap.add_argument("--mode", choices=("remote", "shared"), default="remote")
    ap.add_argument("--keep", type=Path, help="keep the logs and data in this (new) folder")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="lane-load-") as tmp, ExitStack() as stack:
        work = Path(tmp) if args.keep is None else args.keep
        work.mkdir(parents=True, exist_ok=True)
        clip = work / "short.mp4"
        subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", "-f", "lavfi", "-i",
                        "testsrc=size=160x120:rate=10", "-frames:v", "10", "-pix_fmt", "yuv420p", str(clip)],
                       check=True)
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        shared = {"MAX_QUEUED": args.jobs + 10}
        if args.mode == "remote":
            db = stack.enter_context(postgres_db())
            shared.update(QUEUE=REDIS, QUEUE_NAME=f"lane-load-{secrets.token_hex(4)}", DATABASE_URL=db,
                          WORKER_TOKEN=secrets.token_hex(16))
        web = spawn([sys.executable, "app.py", "--no-worker", "--port", str(port), "--data-dir", str(work / "web")],
                    work / "web.log", shared)
        stack.callback(stop, web)
        logs = []
        for n in range(args.workers):
            logs.append(work / f"w{n}.log")
            data = work / (f"w{n}" if args.mode == "remote" else "web")
            extra = {"SERVER_URL": url} if args.mode == "remote" else {}
            stack.callback(stop, spawn([sys.executable, "-m", "web.worker", "--data-dir", str(data)], logs[-1],
                                       {**shared, **extra}))
        wait_workers(url, args.workers)
        result = drive_load(url, clip, jobs=args.jobs, pollers=args.pollers)
        text = "".join(p.read_text() for p in logs if p.exists())
        if args.mode == "remote":
            import redis

            client = redis.Redis.from_url(REDIS)
            for key in client.scan_iter(match=f"*{shared['QUEUE_NAME']}*"):
                client.delete(key)
    done = sum(j["status"] == "done" for j in result.jobs)
    twice = [j["id"] for j in result.jobs if j.get("attempts", 1) != 1]
    overlaps = overlapping_runs(text)
    p99 = result.p(0.99)
    print(f"{args.jobs} jobs, {args.workers} workers, mode {args.mode}: {result.seconds:.1f} s "
          f"({args.jobs / result.seconds:.2f} jobs/s)")
    print(f"  done {done}/{args.jobs} {'PASS' if done == args.jobs else 'FAIL'}")
    print(f"  run more than once: {len(twice)}, overlapping runs: {len(overlaps)} "
          f"{'PASS' if not twice and not overlaps else 'FAIL'}")
    print(f"  HTTP statuses {dict(sorted(result.statuses.items()))}; 5xx {result.server_errors()} "
          f"{'PASS' if result.server_errors() == 0 else 'FAIL'}")
    print(f"  status polls {len(result.poll_ms)}: p50 {result.p(0.5):.1f} ms, p99 {p99:.1f} ms, "
          f"max {max(result.poll_ms, default=0):.1f} ms {'PASS' if p99 < P99_BAR_MS else 'FAIL'} (p99 < {P99_BAR_MS:g})")
    for job in result.jobs:
        if job["status"] != "done":
            print(f"  not done: {job['id']} {job['status']}: {job.get('error')}")
    ok = done == args.jobs and not twice and not overlaps and result.server_errors() == 0 and p99 < P99_BAR_MS
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""Scaling across workers (issue 11): one pinned worker on a clip unsplit, against two
pinned workers on the same clip split into segments, through the many-machine path.

Usage::

    .venv/bin/python bench/bench_scaling.py [--clip PATH] [--seconds 64] [--segment 16]
        [--lead 3] [--size 1280x720] [--mode remote|shared] [--only single|split]

1. Makes the clip: ``--clip`` (default the shared 720p dash-cam segment) looped to
   ``--seconds`` by stream copy, scaled once to ``--size`` when that differs.
2. For each configuration starts the web app (``app.py --no-worker``) and workers
   pinned with ``taskset -c <core>``. ``remote`` (default): Redis queue, a PostgreSQL
   database made for the run and dropped after, every worker with its own data dir and
   files over HTTP with the worker token, as on many machines. ``shared``: the embedded
   SQLite queue and store, one data dir.
   ``single``: one worker on core 0, ``SEGMENT_S=0``. ``split``: two workers on cores 0
   and 1, ``SEGMENT_S=--segment``.
3. Times each job from the upload's 202 to ``done`` (the API polled every 50 ms), and
   prints the ratio split / single (the issue's bar: <= 0.6), video-hours per
   worker-hour, and the cost of the transfer paths: the user's upload (POST), the
   result's download (GET) and the worker's HTTP fetch + publish of the input, MB/s.

A timing script, not a test: on a busy machine the figures are rough.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from contextlib import ExitStack, contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench import loop_clip  # noqa: E402  (bench/bench.py, beside this script)
from lane.io.video import ffmpeg_exe, probe_video  # noqa: E402

DEFAULT_CLIP = ROOT.parent / "shared" / "data" / "videos" / "carnd_adv_project_video_shadow_segment.mp4"
REDIS = os.environ.get("LANE_BENCH_REDIS", "redis://127.0.0.1:6379/0")
POSTGRES = os.environ.get("LANE_BENCH_POSTGRES", "postgresql://postgres@127.0.0.1:5432/postgres")
POLL_S = 0.05
TIMEOUT_S = 3600.0


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def make_clip(src: Path, folder: Path, seconds: float, size: str | None) -> Path:
    looped = loop_clip(src, folder / "looped.mp4", seconds)
    info = probe_video(looped)
    if size is None or size == f"{info.width}x{info.height}":
        return looped
    scaled = folder / f"clip-{size}.mp4"
    w, h = size.split("x")
    subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", "-y", "-i", str(looped),
                    "-vf", f"scale={w}:{h}", "-c:v", "libx264", "-preset", "veryfast", "-c:a", "copy",
                    str(scaled)], check=True)
    return scaled


@contextmanager
def postgres_db():
    import psycopg

    name = f"lane_bench_{secrets.token_hex(4)}"
    with psycopg.connect(POSTGRES, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
        try:
            yield POSTGRES.rsplit("/", 1)[0] + "/" + name
        finally:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def env(**settings) -> dict[str, str]:
    out = {k: v for k, v in os.environ.items() if not k.startswith("LANE_")}
    out.update({f"LANE_{k}": str(v) for k, v in settings.items()})
    return out


def spawn(cmd: list[str], log: Path, settings: dict, core: int | None = None) -> subprocess.Popen:
    if core is not None:
        cmd = ["taskset", "-c", str(core), *cmd]
    with open(log, "ab") as out:
        return subprocess.Popen(cmd, cwd=ROOT, env=env(**settings), stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            proc.wait()


def get_json(url: str, headers: dict | None = None) -> dict:
    with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=30) as r:
        return json.load(r)


def wait_workers(url: str, count: int) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if get_json(url + "/api/health")["workers"]["count"] >= count:
                return
        except OSError:
            pass
        time.sleep(0.2)
    raise SystemExit("workers did not come up; see the logs in the run folder")


def upload(url: str, clip: Path) -> tuple[dict, float]:
    from werkzeug.datastructures import FileStorage, MultiDict
    from werkzeug.test import encode_multipart

    boundary, body = encode_multipart(MultiDict({"video": FileStorage(io.BytesIO(clip.read_bytes()),
                                                                      filename=clip.name)}))
    req = urllib.request.Request(url + "/api/jobs", data=body, method="POST",
                                 headers={"Content-Type": f"multipart/form-data; boundary={boundary}"})
    t0 = time.perf_counter()
    with urllib.request.urlopen(req, timeout=600) as r:
        job = json.load(r)
    return job, time.perf_counter() - t0


def run_config(name: str, clip: Path, work: Path, args, *, workers: int, segment_s: float) -> dict:
    """Start the web app and ``workers`` pinned workers, run one job, return its figures."""
    folder = work / name
    folder.mkdir()
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    with ExitStack() as stack:
        if args.mode == "remote":
            db = stack.enter_context(postgres_db())
            shared = {"QUEUE": REDIS, "QUEUE_NAME": f"lane-bench-{secrets.token_hex(4)}", "DATABASE_URL": db,
                      "WORKER_TOKEN": secrets.token_hex(16)}
        else:
            shared = {}
        web = spawn([sys.executable, "app.py", "--no-worker", "--port", str(port), "--data-dir",
                     str(folder / "web")], folder / "web.log", shared)
        stack.callback(stop, web)
        for core in range(workers):
            data = folder / (f"worker{core}" if args.mode == "remote" else "web")
            extra = {"SERVER_URL": url} if args.mode == "remote" else {}
            proc = spawn([sys.executable, "-m", "web.worker", "--data-dir", str(data)], folder / f"w{core}.log",
                         {**shared, **extra, "SEGMENT_S": segment_s, "SEGMENT_LEAD_S": args.lead,
                          "PRESET": args.preset}, core=core)
            stack.callback(stop, proc)
        wait_workers(url, workers)
        job, upload_s = upload(url, clip)
        t0 = time.perf_counter()
        while (job := get_json(f"{url}/api/jobs/{job['id']}"))["status"] not in ("done", "failed"):
            if time.perf_counter() - t0 > TIMEOUT_S:
                raise SystemExit(f"{name}: not done after {TIMEOUT_S} s")
            time.sleep(POLL_S)
        seconds = time.perf_counter() - t0
        if job["status"] != "done":
            raise SystemExit(f"{name}: job failed: {job['error']}")
        t1 = time.perf_counter()
        with urllib.request.urlopen(f"{url}/api/jobs/{job['id']}/video", timeout=600) as r:
            out_bytes = len(r.read())
        download_s = time.perf_counter() - t1
        timeline = segment_timeline(shared.get("DATABASE_URL") or folder / "web" / "jobs.sqlite3", job["id"])
        transfer = worker_transfer(url, shared, job["id"], folder) if args.mode == "remote" else {}
        if args.mode == "remote":
            import redis

            client = redis.Redis.from_url(REDIS)
            for key in client.scan_iter(match=f"*{shared['QUEUE_NAME']}*"):
                client.delete(key)
    duration = job["input"]["duration"]
    return {"config": name, "workers": workers, "segment_s": segment_s, "seconds": round(seconds, 2),
            "frames": job["frames_done"], "segments": job["summary"]["processing"].get("segments", 1),
            "video_h_per_worker_h": round(duration / seconds / workers, 3),
            "upload_MBps": round(clip.stat().st_size / upload_s / 1e6, 1),
            "download_MBps": round(out_bytes / download_s / 1e6, 1), **transfer, "timeline": timeline}


def segment_timeline(where, job_id: str) -> list[str]:
    """When each segment ran and how long the join took (database clock), for the log."""
    from web.store import JobStore

    store = JobStore(where)
    try:
        job = store.db.execute("SELECT started_at, finished_at FROM jobs WHERE id = ?", (job_id,)).fetchone()
        rows = store.db.execute("SELECT idx, start_frame, end_frame, started_at, finished_at, frames_done"
                                " FROM segments WHERE job_id = ? ORDER BY idx", (job_id,)).fetchall()
    finally:
        store.close()
    if not rows:
        return []
    t0 = min(r["started_at"] for r in rows)
    lines = [f"segment {r['idx']}: {r['frames_done']} frames, {r['started_at'] - t0:6.1f} s -> "
             f"{r['finished_at'] - t0:6.1f} s ({r['finished_at'] - r['started_at']:.1f} s)" for r in rows]
    last = max(r["finished_at"] for r in rows)
    lines.append(f"join: {job['finished_at'] - last:.1f} s after the last segment")
    return lines


def worker_transfer(url: str, shared: dict, job_id: str, folder: Path) -> dict:
    """Time the worker's own path: HTTP fetch of the input, publish of a copy of it."""
    from web.store import JobStore
    from web.transfer import HttpFiles

    scratch = folder / "transfer"
    files = HttpFiles(url, shared["WORKER_TOKEN"], scratch)
    store = JobStore(shared["DATABASE_URL"])
    store.db.execute("UPDATE jobs SET status = 'running' WHERE id = ?", (job_id,))  # writable again
    try:
        with files.workspace(job_id) as work:
            t0 = time.perf_counter()
            src = files.fetch(job_id, "input", work)
            fetch_s = time.perf_counter() - t0
            shutil.copy(src, work / "bench-copy.bin")
            t1 = time.perf_counter()
            files.publish(job_id, "bench-copy.bin", work)
            publish_s = time.perf_counter() - t1
            size = src.stat().st_size
    finally:
        store.db.execute("UPDATE jobs SET status = 'done' WHERE id = ?", (job_id,))
        store.close()
    return {"worker_fetch_MBps": round(size / fetch_s / 1e6, 1), "worker_publish_MBps": round(size / publish_s / 1e6, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clip", type=Path, default=DEFAULT_CLIP)
    ap.add_argument("--seconds", type=float, default=64.0)
    ap.add_argument("--segment", type=float, default=16.0, help="SEGMENT_S of the split run")
    ap.add_argument("--lead", type=float, default=3.0, help="SEGMENT_LEAD_S")
    ap.add_argument("--size", default=None, help="scale the clip to WxH first (e.g. 1920x1080)")
    ap.add_argument("--preset", default="veryfast")
    ap.add_argument("--mode", choices=("remote", "shared"), default="remote")
    ap.add_argument("--only", choices=("single", "split"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if shutil.which("taskset") is None:
        raise SystemExit("taskset (util-linux) is needed to pin workers to cores")
    with tempfile.TemporaryDirectory(prefix="lane-scaling-") as tmp:
        work = Path(tmp)
        clip = make_clip(args.clip, work, args.seconds, args.size)
        info = probe_video(clip)
        results = []
        if args.only in (None, "single"):
            results.append(run_config("single", clip, work, args, workers=1, segment_s=0))
        if args.only in (None, "split"):
            results.append(run_config("split", clip, work, args, workers=2, segment_s=args.segment))
    figures = {"clip": f"{info.width}x{info.height} {info.duration_s:.1f} s {info.fps:g} fps", "mode": args.mode,
               "runs": results}
    if len(results) == 2:
        figures["split_over_single"] = round(results[1]["seconds"] / results[0]["seconds"], 3)
    if args.json:
        print(json.dumps(figures, indent=1))
        return 0
    print(f"clip {figures['clip']}, mode {args.mode}, preset {args.preset}, lead-in {args.lead:g} s")
    for r in results:
        print(f"  {r['config']:6s} {r['workers']} worker(s) pinned, {r['segments']} segment(s): {r['seconds']:7.2f} s,"
              f" {r['video_h_per_worker_h']:.3f} video-h per worker-h, upload {r['upload_MBps']} MB/s,"
              f" download {r['download_MBps']} MB/s"
              + (f", worker fetch {r['worker_fetch_MBps']} / publish {r['worker_publish_MBps']} MB/s"
                 if "worker_fetch_MBps" in r else ""))
        for line in r["timeline"]:
            print(f"      {line}")
    if "split_over_single" in figures:
        print(f"  split / single = {figures['split_over_single']:.3f}  (target <= 0.6)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

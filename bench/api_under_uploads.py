"""API latency while uploads stream in and are probed (issue 9, item 7), and upload disk cost.

Usage::

    .venv/bin/python bench/api_under_uploads.py [--uploads 8] [--seconds 3] [--size 1920x1080]

1. Makes one clip with the bundled ffmpeg (``--size``, 10 s, high bitrate, so the probe and
   the one-frame decode check do real work) and starts ``python app.py --no-worker`` on a
   temporary data dir (no worker: the figure is about the web process).
2. Baseline: a poller GETs ``/api/jobs``, ``/api/jobs/<id>`` and ``/api/health`` in turn for
   ``--seconds`` and records each answer's time.
3. Load: ``--uploads`` clients upload the clip at once, each body paced over ``--seconds``
   (slow uploads), while the poller keeps going until every upload was answered.
4. Prints p50 / p99 / max of both phases, the upload answers, and how many requests failed.

A timing script, not a test; figures depend on the machine's load.
"""

from __future__ import annotations

import argparse
import http.client
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lane.io.probe import ffmpeg_exe  # noqa: E402
from tests.faulthelpers import raw_post, running_app  # noqa: E402


def make_clip(path: Path, size: str) -> Path:
    subprocess.run([ffmpeg_exe(), "-v", "error", "-y", "-f", "lavfi", "-i", f"testsrc2=size={size}:rate=30",
                    "-t", "10", "-c:v", "libx264", "-preset", "ultrafast", "-b:v", "4M", str(path)],
                   check=True, timeout=300)
    return path


def multipart(video: bytes) -> tuple[str, bytes]:
    boundary = "benchboundary7d1f"
    head = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"video\"; filename=\"clip.mp4\"\r\n"
            "Content-Type: video/mp4\r\n\r\n").encode()
    return boundary, head + video + f"\r\n--{boundary}--\r\n".encode()


class Poller(threading.Thread):
    def __init__(self, port: int, paths: list[str]):
        super().__init__(daemon=True)
        self.port, self.paths = port, paths
        self.times: list[float] = []
        self.failures = 0
        self.stop = threading.Event()

    def run(self) -> None:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)
        i = 0
        while not self.stop.is_set():
            path = self.paths[i % len(self.paths)]
            i += 1
            start = time.perf_counter()
            try:
                conn.request("GET", path)
                response = conn.getresponse()
                response.read()
                ok = response.status == 200
            except OSError:
                ok = False
                conn.close()
                conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)
            self.times.append(time.perf_counter() - start)
            self.failures += not ok
            time.sleep(0.02)
        conn.close()


def figures(times: list[float]) -> str:
    ms = sorted(t * 1000 for t in times)
    p99 = ms[min(len(ms) - 1, int(0.99 * len(ms)))]
    return f"n={len(ms)} p50={statistics.median(ms):.1f} ms p99={p99:.1f} ms max={ms[-1]:.1f} ms"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--uploads", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--size", default="1920x1080")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        clip = make_clip(tmp_path / "clip.mp4", args.size)
        boundary, body = multipart(clip.read_bytes())
        pace = args.seconds / max(1, len(body) // (64 << 10))
        with running_app(tmp_path, "--no-worker", wait_worker=False) as app:
            first = raw_post(app.port, "/api/jobs", body=body, content_type=f"multipart/form-data; boundary={boundary}")
            job_id = __import__("json").loads(first.body)["id"]
            paths = ["/api/jobs", f"/api/jobs/{job_id}", "/api/health"]
            base = Poller(app.port, paths)
            base.start()
            time.sleep(args.seconds)
            base.stop.set()
            base.join()
            load = Poller(app.port, paths)
            answers: list = [None] * args.uploads

            def upload(i: int) -> None:
                answers[i] = raw_post(app.port, "/api/jobs", body=body, pace_s=pace, timeout_s=300,
                                      content_type=f"multipart/form-data; boundary={boundary}")

            threads = [threading.Thread(target=upload, args=(i,)) for i in range(args.uploads)]
            load.start()
            started = time.perf_counter()
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            took = time.perf_counter() - started
            load.stop.set()
            load.join()
        print(f"clip {args.size}, {len(body) / 1e6:.1f} MB a body, {args.uploads} uploads paced over "
              f"{args.seconds:.0f} s each (all answered after {took:.1f} s)")
        print(f"API baseline:      {figures(base.times)}, failures {base.failures}")
        print(f"API under uploads: {figures(load.times)}, failures {load.failures}")
        print("upload answers:", sorted(a.status for a in answers))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Load on a running web app: many uploads at once, status polled meanwhile (issue 11).

Used by ``tests/test_load.py`` (a few dozen jobs, every CI run) and ``bench/load.py``
(200 jobs, figures printed). Real HTTP with the standard library; no pytest here.
"""

from __future__ import annotations

import io
import json
import random
import threading
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from werkzeug.datastructures import FileStorage, MultiDict
from werkzeug.test import encode_multipart


@dataclass
class LoadResult:
    jobs: list[dict] = field(default_factory=list)       # final records
    statuses: dict[int, int] = field(default_factory=dict)  # HTTP status -> count, every request
    poll_ms: list[float] = field(default_factory=list)    # latency of each status poll
    seconds: float = 0.0

    def p(self, q: float) -> float:
        ordered = sorted(self.poll_ms)
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else 0.0

    def server_errors(self) -> int:
        return sum(n for code, n in self.statuses.items() if code >= 500)


def _request(req: urllib.request.Request, result: LoadResult, lock: threading.Lock) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            code, body = r.status, r.read()
    except urllib.error.HTTPError as exc:
        code, body = exc.code, exc.read()
    with lock:
        result.statuses[code] = result.statuses.get(code, 0) + 1
    return code, body


def drive_load(url: str, clip: Path, *, jobs: int, uploaders: int = 4, pollers: int = 4,
               timeout_s: float = 1800.0, seed: int = 11) -> LoadResult:
    """Upload ``jobs`` copies of ``clip`` at once, poll their status until all end; return what was seen."""
    result, lock = LoadResult(), threading.Lock()
    boundary, body = encode_multipart(MultiDict({"video": FileStorage(io.BytesIO(clip.read_bytes()),
                                                                      filename=clip.name)}))
    headers = {"Content-Type": f"multipart/form-data; boundary={boundary}"}
    ids: list[str] = []
    t0 = time.perf_counter()

    def upload(_: int) -> None:
        code, data = _request(urllib.request.Request(url + "/api/jobs", data=body, method="POST", headers=headers),
                              result, lock)
        if code == 202:
            with lock:
                ids.append(json.loads(data)["id"])

    final: dict[str, dict] = {}
    stop = threading.Event()

    def poll(n: int) -> None:
        rng = random.Random(seed + n)
        while not stop.is_set():
            with lock:
                open_ids = [i for i in ids if i not in final]
            if not open_ids:
                time.sleep(0.01)
                continue
            job_id = rng.choice(open_ids)
            started = time.perf_counter()
            code, data = _request(urllib.request.Request(f"{url}/api/jobs/{job_id}"), result, lock)
            with lock:
                result.poll_ms.append((time.perf_counter() - started) * 1000)
                if code == 200 and (job := json.loads(data))["status"] in ("done", "failed"):
                    final[job_id] = job

    threads = [threading.Thread(target=poll, args=(n,), daemon=True) for n in range(pollers)]
    for t in threads:
        t.start()
    with ThreadPoolExecutor(uploaders) as pool:
        list(pool.map(upload, range(jobs)))
    deadline = time.monotonic() + timeout_s
    while len(final) < len(ids) and time.monotonic() < deadline:
        time.sleep(0.1)
    stop.set()
    for t in threads:
        t.join(timeout=30)
    result.seconds = time.perf_counter() - t0
    result.jobs = [final.get(i) or {"id": i, "status": "unfinished"} for i in ids]
    return result


def overlapping_runs(log_text: str) -> list[str]:
    """Job ids whose runs overlap in time across worker logs ("started" .. "done/failed/stopped")."""
    import re

    runs: dict[str, list[tuple[float, float | None]]] = {}
    pattern = re.compile(r"^(\S+ \S+) \d+ lane\.worker \w+ job (\S+): (started|done|failed|stopped)", re.M)
    for stamp, job_id, what in pattern.findall(log_text):
        t = time.mktime(time.strptime(stamp.split(",")[0], "%Y-%m-%d %H:%M:%S")) + int(stamp.split(",")[1]) / 1000
        spans = runs.setdefault(job_id, [])
        if what == "started":
            spans.append((t, None))
        elif spans and spans[-1][1] is None:
            spans[-1] = (spans[-1][0], t)
    bad = []
    for job_id, spans in runs.items():
        spans.sort()
        for (_, a1), (b0, _) in zip(spans, spans[1:]):
            if a1 is None or b0 < a1:
                bad.append(job_id)
                break
    return bad

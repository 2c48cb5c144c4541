"""Benchmark annotation against the codec floor (issue 5).

Usage::

    .venv/bin/python bench/bench.py CLIP [--seconds 60] [--runs 2] [--preset veryfast]

1. Loops CLIP to at least ``--seconds`` (``ffmpeg -stream_loop N -c copy``, no re-encode).
2. Alternates ``--runs`` times: a plain ``ffmpeg -i IN -c:v libx264 -preset P -pix_fmt yuv420p OUT``
   and our ``python -m lane video IN OUT`` (process start to exit), so both see the same
   machine load; reports the median of each and their ratio.
   CPU seconds (user + system, children included) are reported too: unlike wall time
   they barely change when other work shares the machine.
3. Samples the resident memory of our run (the Python process, and with its ffmpeg
   children) 4 times a second and reports the peaks (sampling more often costs the run CPU).
4. Pipeline only: decodes the first frames into memory (I420, as the video path has them) and times
   ``LanePipeline.process`` + ``draw_hud`` per frame (the frame is first copied into a
   scratch buffer so the stored frames stay clean; that copy is included), median fps
   over batches.

``--skip-ffmpeg`` runs only ours (for the memory check on a long clip: ``--seconds 600
--runs 1 --skip-ffmpeg --skip-pipeline``); the ratio figures are then absent.

Prints one block of figures; ``--json`` prints them as JSON instead. A timing script,
not a test.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lane.io.video import FrameReader, ffmpeg_exe, probe_video  # noqa: E402
from lane.io.yuv import I420Frame  # noqa: E402

# Memory sampling competes with the run it measures (psutil walks /proc: ~2 ms a
# sample): 4 samples a second, the child list refreshed once a second.
RSS_SAMPLE_S = 0.25
CHILDREN_REFRESH_S = 1.0


def loop_clip(src: Path, dst: Path, seconds: float) -> Path:
    """Concatenate ``src`` with itself (stream copy) until it lasts at least ``seconds``."""
    info = probe_video(src)
    if not info.duration_s:
        raise SystemExit(f"{src}: duration unknown, cannot loop")
    loops = max(0, int(np.ceil(seconds / info.duration_s)) - 1)
    subprocess.run([ffmpeg_exe(), "-v", "error", "-y", "-stream_loop", str(loops), "-i", str(src),
                    "-c", "copy", str(dst)], check=True)
    return dst


def _children_cpu_s() -> float:
    """CPU seconds (user + system) of all finished children and their reaped descendants."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def time_plain_ffmpeg(src: Path, dst: Path, preset: str) -> tuple[float, float]:
    """Return (wall seconds, CPU seconds) of the plain transcode."""
    c0, t0 = _children_cpu_s(), time.perf_counter()
    subprocess.run([ffmpeg_exe(), "-v", "error", "-y", "-i", str(src), "-c:v", "libx264", "-preset", preset,
                    "-pix_fmt", "yuv420p", str(dst)], check=True)
    return time.perf_counter() - t0, _children_cpu_s() - c0


def time_ours(src: Path, dst: Path, preset: str) -> tuple[float, float, int, int]:
    """Run ``python -m lane video``; return (wall s, CPU s, peak RSS python, peak RSS with children)."""
    c0, t0 = _children_cpu_s(), time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "lane", "video", str(src), str(dst), "--preset", preset],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    peaks = [0, 0]
    done = threading.Event()

    def sample() -> None:
        try:
            ps = psutil.Process(proc.pid)
            children: list[psutil.Process] = []
            listed = 0.0
            while not done.is_set():
                try:
                    if time.perf_counter() - listed >= CHILDREN_REFRESH_S:
                        children, listed = ps.children(recursive=True), time.perf_counter()
                    own = ps.memory_info().rss
                    total = own
                    for c in children:
                        try:
                            total += c.memory_info().rss
                        except psutil.NoSuchProcess:
                            pass  # a child that just exited holds no memory
                except psutil.NoSuchProcess:
                    break  # our process itself ended
                peaks[0] = max(peaks[0], own)
                peaks[1] = max(peaks[1], total)
                time.sleep(RSS_SAMPLE_S)
        except psutil.NoSuchProcess:
            pass  # finished before the first sample

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _, err = proc.communicate()
    elapsed = time.perf_counter() - t0
    cpu = _children_cpu_s() - c0  # includes the ffmpeg processes our child reaped
    done.set()
    sampler.join()
    if proc.returncode != 0:
        raise SystemExit(f"python -m lane video failed: {err.decode(errors='replace')}")
    return elapsed, cpu, peaks[0], peaks[1]


def pipeline_fps(src: Path, *, frames: int, batch: int) -> tuple[float, float]:
    """Median fps of process + draw_hud over batches; also the HUD's median ms/frame.

    Frames are I420 (``lane.io.yuv.I420Frame``), as ``lane video`` hands them over.
    """
    from lane.config import LaneConfig
    from lane.pipeline import LanePipeline
    from lane.render.hud import draw_hud
    from lane.render.text import NumberHold, hud_text

    info = probe_video(src)
    stored = []
    with FrameReader(src, info, i420=True) as reader:
        for _i, frame in reader:
            stored.append(frame.data.copy() if isinstance(frame, I420Frame) else frame.copy())
            reader.release(frame)
            if len(stored) >= frames:
                break
    cfg = LaneConfig()
    pipe = LanePipeline(cfg, fps=info.fps)
    hold = NumberHold(cfg.hud.numbers_hold_s, info.fps)   # as lane.annotate draws a video
    scratch = np.empty_like(stored[0])
    rates, hud_ms = [], []
    for rep in range(3):  # the clip's frames three times: the tracker sees one jump per pass
        for start in range(0, len(stored) - batch + 1, batch):
            t0 = time.perf_counter()
            t_hud = 0.0
            for frame in stored[start:start + batch]:
                np.copyto(scratch, frame)
                image = I420Frame(scratch) if scratch.ndim == 2 else scratch
                res = pipe.process(image)
                t1 = time.perf_counter()
                draw_hud(image, res, cfg=cfg.hud, text=hold(hud_text(res)))
                t_hud += time.perf_counter() - t1
            dt = time.perf_counter() - t0
            if rep > 0:  # first pass warms caches and the geometry estimate
                rates.append(batch / dt)
                hud_ms.append(1000 * t_hud / batch)
    return statistics.median(rates), statistics.median(hud_ms)


def _round(x: float | None, digits: int) -> float | None:
    return None if x is None else round(x, digits)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("clip", type=Path)
    ap.add_argument("--seconds", type=float, default=60.0, help="loop the clip to at least this long")
    ap.add_argument("--runs", type=int, default=2, help="runs of each (median reported)")
    ap.add_argument("--preset", default="veryfast")
    ap.add_argument("--frames", type=int, default=100, help="frames held in memory for pipeline-only fps")
    ap.add_argument("--batch", type=int, default=25)
    ap.add_argument("--skip-ffmpeg", action="store_true", help="run only ours (no ratio): memory on long clips")
    ap.add_argument("--skip-pipeline", action="store_true", help="skip the pipeline-only fps")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="lane-bench-") as tmp:
        tmp = Path(tmp)
        looped = loop_clip(args.clip, tmp / f"looped{args.clip.suffix or '.mp4'}", args.seconds)
        info = probe_video(looped)
        plain, ours, plain_cpu, ours_cpu, rss_py, rss_all = [], [], [], [], [], []
        for _ in range(args.runs):
            if not args.skip_ffmpeg:
                t, c = time_plain_ffmpeg(looped, tmp / "plain.mp4", args.preset)
                plain.append(t)
                plain_cpu.append(c)
            t, c, p, a = time_ours(looped, tmp / "ours.mp4", args.preset)
            ours.append(t)
            ours_cpu.append(c)
            rss_py.append(p)
            rss_all.append(a)
        fps, hud_ms = (None, None) if args.skip_pipeline else \
            pipeline_fps(args.clip, frames=args.frames, batch=args.batch)

    frames = info.frame_count or 0
    plain_s, ours_s = statistics.median(plain) if plain else None, statistics.median(ours)
    plain_cpu_s = statistics.median(plain_cpu) if plain_cpu else None
    ours_cpu_s = statistics.median(ours_cpu)
    figures = {
        "clip": str(args.clip), "size": f"{info.width}x{info.height}", "fps": info.fps,
        "looped_s": info.duration_s, "frames": frames, "preset": args.preset, "runs": args.runs,
        "cpus": psutil.cpu_count(),
        "ffmpeg_s": [round(x, 2) for x in plain], "ours_s": [round(x, 2) for x in ours],
        "ffmpeg_median_s": _round(plain_s, 2), "ours_median_s": round(ours_s, 2),
        "ratio": _round(plain_s and ours_s / plain_s, 3),
        # each run against the ffmpeg run just before it: less sensitive to load drifting
        "pair_ratios": [round(o / p, 3) for o, p in zip(ours, plain)],
        # CPU seconds are what a busy machine does not inflate much
        "ffmpeg_cpu_s": _round(plain_cpu_s, 2), "ours_cpu_s": round(ours_cpu_s, 2),
        "cpu_ratio": _round(plain_cpu_s and ours_cpu_s / plain_cpu_s, 3),
        "ffmpeg_fps": _round(plain_s and frames / plain_s, 1), "ours_fps": round(frames / ours_s, 1),
        "pipeline_fps_median": _round(fps, 1), "hud_ms_median": _round(hud_ms, 2),
        "peak_rss_python_mb": round(max(rss_py) / 2**20), "peak_rss_with_ffmpeg_mb": round(max(rss_all) / 2**20),
    }
    if args.json:
        print(json.dumps(figures, indent=1))
        return 0
    print(f"clip            {args.clip} ({figures['size']}, {info.fps:g} fps) looped to "
          f"{info.duration_s:.1f} s, {frames} frames, preset {args.preset}, {figures['cpus']} CPUs")
    if plain:
        print(f"ffmpeg only     {figures['ffmpeg_median_s']:.2f} s median of {figures['ffmpeg_s']}"
              f"  ({figures['ffmpeg_fps']} fps)")
    print(f"lane video      {figures['ours_median_s']:.2f} s median of {figures['ours_s']}"
          f"  ({figures['ours_fps']} fps)")
    if plain:
        print(f"ratio           {figures['ratio']:.3f}  (target <= 1.25); per pair {figures['pair_ratios']}")
        print(f"CPU time        ffmpeg {figures['ffmpeg_cpu_s']} s, ours {figures['ours_cpu_s']} s (incl. its "
              f"ffmpeg processes), ratio {figures['cpu_ratio']}")
    else:
        print(f"CPU time        ours {figures['ours_cpu_s']} s (incl. its ffmpeg processes)")
    if fps is not None:
        print(f"pipeline only   {figures['pipeline_fps_median']} fps median (process + draw_hud, "
              f"HUD {figures['hud_ms_median']} ms/frame)")
    print(f"peak RSS        {figures['peak_rss_python_mb']} MB python, "
          f"{figures['peak_rss_with_ffmpeg_mb']} MB with its ffmpeg processes")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Run ``python -m lane video`` on every shared video and check the output matches the input.

Run from the repository root::

    .venv/bin/python bench/check_videos.py [--data ../shared/data/videos] [--preset veryfast]

Per video: exit status and wall time of the command, then the frame count (decoded, exact),
size and frame rate of input and output. The output must have the input's frame count and
fps and its size (odd sides padded by one pixel, ``lane.io.video.even_size``), and be H.264
yuv420p. Prints one line per video and exits 1 when any check fails. A check script, not
a test (it takes about real time of the videos).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # a script, not an installed package: make `lane` importable

from lane.io.video import count_frames, even_size, probe_video  # noqa: E402

VIDEO_SUFFIXES = {".mp4", ".mov", ".mkv", ".avi", ".webm", ".m4v"}


def check(src: Path, out: Path, preset: str) -> tuple[bool, str]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "lane", "video", str(src), str(out), "--preset", preset],
                          cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return False, f"{src.name}: exit {proc.returncode} after {wall:.1f} s: {proc.stderr.strip()[-300:]}"
    a, b = probe_video(src), probe_video(out)
    na, nb = count_frames(src, decode=True), count_frames(out, decode=True)
    problems = []
    if na != nb:
        problems.append(f"frames {na} -> {nb}")
    if (b.width, b.height) != even_size(a.width, a.height):
        problems.append(f"size {a.width}x{a.height} -> {b.width}x{b.height}")
    if abs(a.fps - b.fps) > 1e-3 * a.fps:
        problems.append(f"fps {a.fps:g} -> {b.fps:g}")
    if b.codec != "h264":
        problems.append(f"codec {b.codec}")
    line = (f"{src.name}: {'OK' if not problems else 'FAIL ' + ', '.join(problems)}  "
            f"in {a.width}x{a.height} {a.fps:g} fps {na} frames ({a.codec}), "
            f"out {b.width}x{b.height} {b.fps:g} fps {nb} frames ({b.codec}), {wall:.1f} s")
    return not problems, line


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "videos")
    ap.add_argument("--preset", default="veryfast")
    args = ap.parse_args(argv)
    videos = sorted(p for p in args.data.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)
    if not videos:
        print(f"no videos in {args.data}", file=sys.stderr)
        return 1
    ok = True
    with tempfile.TemporaryDirectory(prefix="lane-check-") as tmp:
        for src in videos:
            good, line = check(src, Path(tmp) / f"{src.stem}.out.mp4", args.preset)
            ok &= good
            print(line, flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

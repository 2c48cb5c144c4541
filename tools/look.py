"""Write debug PNGs of frames: the frame with the fitted lines, the bird's-eye colour view
and the bird's-eye mask with the search windows, side by side.

    .venv/bin/python tools/look.py OUT_DIR FILE [FILE ...] [--frames 0,50,100] [--warm 10]
    .venv/bin/python tools/look.py OUT_DIR FILE --labels LABELS --condition "jpeg:quality=20"

FILE is an image or a video; for a video the listed frames are written (each after
``--warm`` earlier frames through the same pipeline, so the tracker is warmed up).
``--condition SPEC`` perturbs every frame read as ``lane eval --conditions SPEC`` does (the
same noise for the same ``--seed``, when FILE lies under the folder of ``--labels``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from lane.config import LaneConfig
from lane.evaluate import earlier_frames
from lane.evaluation.conditions import parse_condition
from lane.geometry.road import warp_to_bev
from lane.pipeline import LanePipeline


def panel(frame: np.ndarray, pipe: LanePipeline, res, gt=None) -> np.ndarray:
    """Return one BGR debug image for a processed frame (``gt``: TuSimple label line, drawn blue)."""
    g = pipe.geometry
    out = frame.copy()
    if gt is not None:
        for lane_xs in gt["lanes"]:
            for x, y in zip(lane_xs, gt["h_samples"]):
                if x >= 0:
                    cv2.circle(out, (int(x), int(y)), 4, (255, 80, 0), -1)
    h, w = out.shape[:2]
    cv2.line(out, (0, int(g.bottom_y)), (w, int(g.bottom_y)), (255, 0, 255), 1)
    cv2.circle(out, (int(g.vanishing_point[0]), int(g.vanishing_point[1])), 6, (255, 0, 255), 2)
    for ln, col in ((res.left, (0, 0, 255)), (res.right, (0, 255, 0))):
        if ln is not None and len(ln.image_xy) > 1:
            cv2.polylines(out, [np.round(ln.image_xy).astype(np.int32)], False, col, 2)
    txt = f"#{res.frame_index} {res.status} off={res.offset_m} w={res.lane_width_m} R={res.radius_m} src={g.source}"
    cv2.putText(out, txt.replace("None", "-"), (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 255, 255), 2)
    bev = warp_to_bev(frame, g)
    mask = np.zeros_like(bev)
    if res.debug is not None and res.debug.bev_mask is not None:
        mask = cv2.cvtColor(res.debug.bev_mask, cv2.COLOR_GRAY2BGR)
        for x0, y0, x1, y1 in res.debug.windows:
            cv2.rectangle(mask, (x0, y0), (x1, y1), (255, 128, 0), 1)
    ys = np.arange(bev.shape[0], dtype=np.float64)
    for ln, col in ((res.left, (0, 0, 255)), (res.right, (0, 255, 0))):
        if ln is not None:
            a, b, c = ln.bev_fit
            pts = np.column_stack([(a * ys + b) * ys + c, ys]).astype(np.int32)
            cv2.polylines(mask, [pts], False, col, 1)
            cv2.polylines(bev, [pts], False, col, 1)
    cv2.line(mask, (int(g.camera_x_px), 0), (int(g.camera_x_px), bev.shape[0]), (128, 128, 128), 1)
    side = np.hstack([bev, mask])
    scale = h / side.shape[0]
    side = cv2.resize(side, (max(1, int(side.shape[1] * scale)), h), interpolation=cv2.INTER_NEAREST)
    return np.hstack([out, side])


def _perturbation(spec: str | None, seed: int, root: Path | None):
    """``(frame, path, index) -> frame`` under the condition ``spec`` (identity without one),
    its noise keyed by the path relative to ``root`` as ``lane eval --conditions`` keys it."""
    if not spec:
        return lambda frame, path, index: frame
    cond = parse_condition(spec)

    def apply(frame: np.ndarray, path: Path, index: int) -> np.ndarray:
        try:
            key = path.resolve().relative_to(root.resolve()).as_posix() if root is not None else path.name
        except ValueError:   # not under the labels' folder
            key = path.name
        return cond.apply(frame, seed=seed, key=key, index=index)

    return apply


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("files", nargs="+")
    ap.add_argument("--frames", default="0,40,80,120")
    ap.add_argument("--warm", type=int, default=10)
    ap.add_argument("--config")
    ap.add_argument("--scale", type=float, default=0.6, help="output scale")
    ap.add_argument("--labels", help="TuSimple labels: draw the ground truth, feed earlier clip frames first")
    ap.add_argument("--condition", help="image condition SPEC applied to every frame (see `lane eval --help`)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the condition's noise (default 0)")
    args = ap.parse_args(argv)
    perturb = _perturbation(args.condition, args.seed, Path(args.labels).parent if args.labels else None)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = LaneConfig.from_file(args.config) if args.config else LaneConfig()
    labels = {}
    if args.labels:
        for line in Path(args.labels).read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                labels[rec["raw_file"]] = rec
    for f in args.files:
        p = Path(f)
        if p.suffix.lower() in (".mp4", ".avi", ".mov", ".mkv"):
            cap = cv2.VideoCapture(str(p))
            if not cap.isOpened():
                print(f"cannot open {p}", file=sys.stderr)
                continue
            wanted = sorted(int(k) for k in args.frames.split(","))
            pipe, k, frames = LanePipeline(cfg, fps=cap.get(cv2.CAP_PROP_FPS) or 25.0), 0, {}
            while wanted and k <= wanted[-1]:
                ok, frame = cap.read()
                if not ok:
                    break
                frame = perturb(frame, p, k)
                res = pipe.process(frame)
                if k in wanted:
                    frames[k] = panel(frame, pipe, res)
                k += 1
            for k, img in frames.items():
                dst = out / f"{p.stem}_{k:04d}.png"
                cv2.imwrite(str(dst), cv2.resize(img, None, fx=args.scale, fy=args.scale))
                print(dst)
        else:
            frame = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if frame is None:
                print(f"cannot read {p}", file=sys.stderr)
                continue
            pipe = LanePipeline(cfg)
            gt = next((rec for key, rec in labels.items() if str(p).endswith(key)), None)
            earlier = earlier_frames(p) if gt is not None else []
            for k, prev in enumerate(earlier):
                image = cv2.imread(str(prev), cv2.IMREAD_COLOR)
                if image is not None:
                    pipe.process(perturb(image, prev, k))
            frame = perturb(frame, p, len(earlier))
            res = pipe.process(frame)
            dst = out / f"{p.parent.name}_{p.stem}.png"
            cv2.imwrite(str(dst), cv2.resize(panel(frame, pipe, res, gt), None, fx=args.scale, fy=args.scale))
            print(dst, res.status)
    return 0


if __name__ == "__main__":
    sys.exit(main())

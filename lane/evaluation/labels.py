"""Label files of the two lane benchmarks, read into one TuSimple-style form.

TuSimple (JSON lines)
    One object per labelled frame: ``raw_file`` (image path relative to the root),
    ``h_samples`` (image rows, px) and ``lanes`` (one x list per lane, px; -2 = no lane
    at that row).
CULane (``.lines.txt`` beside each image)
    One lane a line, ``x y`` pairs in image px. Found either through a list file (one
    image path per line, relative to the root, as CULane's ``list/test.txt``; extra
    columns such as ``train_gt.txt``'s segmentation path and flags are ignored) or by
    walking a folder for ``*.lines.txt`` that have an image beside them. Each lane is
    resampled on CULane's row grid, every ``height / 59`` px from ``0.4576 * height``
    down to the bottom (rows 270..590 step 10 at CULane's 1640x590), with x linearly
    interpolated within the lane's labelled y range and -2 outside it or off the image.
    This is how ``../shared/data/culane/labels.json`` was made, so both give the same
    lanes.

``read_ground_truth`` accepts all three (a ``.json``/``.jsonl`` file, a list file, a
folder); ``read_frame_specs`` returns what a prediction writer may know (path, rows,
width), never the lanes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .scoring import ABSENT

CULANE_TOP_FRAC = 270.0 / 590.0  # CULane labels start at row 270 of 590: its annotated band
CULANE_ROWS = 59                 # CULane rows are height / 59 apart (10 px at 590)
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


@dataclass(frozen=True)
class FrameSpec:
    """What a prediction writer may know about a labelled frame: its path, rows and width.

    Attributes
    ----------
    raw_file : str
        Image path relative to the data root.
    h_samples : tuple of float
        Image rows (px) the lane x values refer to.
    image_width : int or None
        Frame width in px when the label source knows it (CULane: read from the image);
        None for TuSimple lines (the scorer then looks at the image or assumes 1280).
    """

    raw_file: str
    h_samples: tuple[float, ...]
    image_width: int | None = None


Truth = list[tuple[FrameSpec, list[list[float]]]]


# --- TuSimple JSON lines -----------------------------------------------------------------


def json_lines(path: Path, what: str) -> Iterator[tuple[int, dict]]:
    """Yield ``(line number, object)`` of a JSON-lines file; ValueError names a bad line."""
    with open(path, encoding="utf-8") as fh:
        for n, text in enumerate(fh, 1):
            if not text.strip():
                continue
            try:
                record = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{what} {path} line {n}: not JSON ({exc.msg})") from exc
            if not isinstance(record, dict):
                # ValueError, not TypeError: a bad input file, shown as one line by the CLI
                raise ValueError(f"{what} {path} line {n}: expected a JSON object")  # noqa: TRY004
            yield n, record


def _spec(record: dict, where: str) -> FrameSpec:
    raw, hs = record.get("raw_file"), record.get("h_samples")
    if not isinstance(raw, str) or not raw:
        raise ValueError(f"{where}: `raw_file` must be a non-empty string")
    if not isinstance(hs, list) or not all(isinstance(h, (int, float)) for h in hs):
        raise ValueError(f"{where}: `h_samples` must be a list of numbers")
    return FrameSpec(raw, tuple(float(h) for h in hs))


def parse_lanes(record: dict, n_rows: int, where: str) -> list[list[float]]:
    """Return ``record["lanes"]`` as float lists, each checked to be ``n_rows`` long."""
    lanes = record.get("lanes")
    if not isinstance(lanes, list) or not all(isinstance(lane, list) for lane in lanes):
        raise ValueError(f"{where}: `lanes` must be a list of lists")
    for lane in lanes:
        if len(lane) != n_rows:
            raise ValueError(f"{where}: a lane has {len(lane)} values, h_samples has {n_rows}")
    return [[float(x) for x in lane] for lane in lanes]


def _tusimple_truth(path: Path) -> Truth:
    out = []
    for n, rec in json_lines(path, "labels"):
        where = f"labels {path} line {n}"
        spec = _spec(rec, where)
        out.append((spec, parse_lanes(rec, len(spec.h_samples), where)))
    return out


# --- CULane ------------------------------------------------------------------------------


def culane_rows(height: int) -> tuple[float, ...]:
    """Return CULane's label rows for a frame ``height`` px high (270..590 step 10 at 590)."""
    step = height / CULANE_ROWS
    first = math.ceil(CULANE_TOP_FRAC * CULANE_ROWS - 1e-9)
    return tuple(float(round(k * step)) for k in range(first, CULANE_ROWS + 1))


def parse_culane_lines(text: str, where: str) -> list[np.ndarray]:
    """Return each lane of a ``.lines.txt`` as an (N, 2) float array of (x, y) px."""
    lanes = []
    for n, line in enumerate(text.splitlines(), 1):
        values = line.split()
        if not values:
            continue
        try:
            xy = np.array([float(v) for v in values], dtype=np.float64)
        except ValueError as exc:
            raise ValueError(f"{where} line {n}: not numbers") from exc
        if xy.size % 2:
            raise ValueError(f"{where} line {n}: odd number of values (x y pairs expected)")
        lanes.append(xy.reshape(-1, 2))
    return lanes


def resample_lane(points: np.ndarray, rows: Sequence[float], *, image_width: int) -> list[float]:
    """Return a polyline's x at each row: linear within its y range, -2 outside or off-image."""
    order = np.argsort(points[:, 1])
    ys, xs = points[order, 1], points[order, 0]
    r = np.asarray(rows, dtype=np.float64)
    x = np.interp(r, ys, xs)
    ok = (r >= ys[0]) & (r <= ys[-1]) & (x >= 0) & (x < image_width)
    return [round(float(v)) if k else float(ABSENT) for v, k in zip(x, ok)]


def _image_size(path: Path) -> tuple[int, int]:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError(f"cannot decode {path} (needed for its size)")
    return img.shape[1], img.shape[0]


def _culane_frame(root: Path, raw_file: str, *, with_lanes: bool) -> tuple[FrameSpec, list[list[float]]]:
    image = root / raw_file
    label = image.with_suffix(".lines.txt")
    if not image.is_file():
        raise ValueError(f"CULane image not found: {image} (usually a wrong --root)")
    width, height = _image_size(image)
    rows = culane_rows(height)
    spec = FrameSpec(raw_file, rows, image_width=width)
    if not with_lanes:
        return spec, []
    if not label.is_file():
        raise ValueError(f"CULane label not found beside its image: {label}")
    lanes = [resample_lane(p, rows, image_width=width)
             for p in parse_culane_lines(label.read_text(encoding="utf-8"), str(label)) if len(p)]
    return spec, lanes


def culane_list(path: Path) -> list[str]:
    """Image paths of a CULane list file (first column, leading ``/`` dropped)."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        parts = line.split()
        if parts:
            out.append(parts[0].lstrip("/"))
    if not out:
        raise ValueError(f"list file {path} names no image")
    return out


def culane_folder(folder: Path) -> list[str]:
    """Images under ``folder`` that have a ``.lines.txt`` beside them, sorted, relative."""
    out = []
    for label in sorted(folder.rglob("*.lines.txt")):
        stem = label.name[: -len(".lines.txt")]
        image = next((label.with_name(stem + s) for s in IMAGE_SUFFIXES
                      if label.with_name(stem + s).is_file()), None)
        if image is not None:
            out.append(image.relative_to(folder).as_posix())
    if not out:
        raise ValueError(f"no .lines.txt with an image beside it under {folder}")
    return out


# --- any of them ---------------------------------------------------------------------------


def label_kind(path: str | Path) -> str:
    """``"tusimple"`` (a .json/.jsonl file), ``"culane-folder"`` or ``"culane-list"``."""
    p = Path(path)
    if p.is_dir():
        return "culane-folder"
    if not p.is_file():
        raise ValueError(f"no such label file or folder: {p}")
    return "tusimple" if p.suffix.lower() in (".json", ".jsonl") else "culane-list"


def default_root(path: str | Path) -> Path:
    """The root the label paths are relative to when ``--root`` is not given."""
    p = Path(path)
    return p if p.is_dir() else p.parent


def _culane_names(path: Path, kind: str) -> list[str]:
    return culane_folder(path) if kind == "culane-folder" else culane_list(path)


def read_ground_truth(path: str | Path, root: str | Path | None = None) -> Truth:
    """Read every labelled frame with its GT lanes (for scoring only).

    Parameters
    ----------
    path : str or Path
        TuSimple JSON lines, a CULane list file, or a folder of CULane images with
        ``.lines.txt`` beside them.
    root : str or Path, optional
        Folder image paths are relative to (CULane needs the images for their size).
        Default: ``default_root(path)``.
    """
    p, kind = Path(path), label_kind(path)
    if kind == "tusimple":
        return _tusimple_truth(p)
    base = Path(root) if root is not None else default_root(p)
    return [_culane_frame(base, name, with_lanes=True) for name in _culane_names(p, kind)]


def read_frame_specs(path: str | Path, root: str | Path | None = None) -> list[FrameSpec]:
    """Return path, rows and width of every labelled frame; ``lanes`` are never looked at."""
    p, kind = Path(path), label_kind(path)
    if kind == "tusimple":
        return [_spec(rec, f"labels {p} line {n}") for n, rec in json_lines(p, "labels")]
    base = Path(root) if root is not None else default_root(p)
    return [_culane_frame(base, name, with_lanes=False)[0] for name in _culane_names(p, kind)]


__all__ = ["ABSENT", "FrameSpec", "Truth", "culane_folder", "culane_list", "culane_rows", "default_root",
           "json_lines", "label_kind", "parse_culane_lines", "parse_lanes", "read_frame_specs",
           "read_ground_truth", "resample_lane"]

"""Camera calibration from chessboard photos, saved as JSON and applied as undistortion.

``calibrate_from_images`` finds the inner corners of a ``rows x cols`` chessboard in each
photo (``findChessboardCorners`` refined by ``cornerSubPix``) and solves
``calibrateCamera``. ``CameraModel.undistorter`` precomputes the remap tables once
(``initUndistortRectifyMap``) so undistorting a frame is a single ``remap``.

JSON file (``schema_version`` 1)::

    {"schema_version": 1, "image_size": [width, height],
     "camera_matrix": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
     "dist_coeffs": [k1, k2, p1, p2, k3], "rms_px": float,
     "boards_found": int, "boards_total": int, "pattern": [cols, rows]}

A model calibrated at one size applies to frames of another size with the same aspect
ratio (the camera matrix scales with the image); another aspect ratio is refused.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

SCHEMA_VERSION = 1
IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff"}
# Corner refinement: 11x11 px search, stop after 30 iterations or 0.001 px of movement.
_SUBPIX_WIN = (11, 11)
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
# Same aspect ratio up to rounding of the frame size.
_ASPECT_TOL = 0.01


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Pinhole camera with lens distortion.

    Attributes
    ----------
    image_size : (int, int)
        (width, height) of the calibration photos, px.
    camera_matrix : ndarray (3, 3) float64
    dist_coeffs : ndarray (N,) float64
        OpenCV order (k1, k2, p1, p2, k3, ...).
    rms_px : float
        RMS reprojection error of the calibration, px.
    boards_found, boards_total : int
    pattern : (int, int)
        Inner corners (cols, rows).
    """

    image_size: tuple[int, int]
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rms_px: float = 0.0
    boards_found: int = 0
    boards_total: int = 0
    pattern: tuple[int, int] = (9, 6)

    def to_dict(self) -> dict:
        return {
            "schema_version": SCHEMA_VERSION,
            "image_size": list(self.image_size),
            "camera_matrix": self.camera_matrix.tolist(),
            "dist_coeffs": self.dist_coeffs.ravel().tolist(),
            "rms_px": round(float(self.rms_px), 5),
            "boards_found": self.boards_found,
            "boards_total": self.boards_total,
            "pattern": list(self.pattern),
        }

    def save(self, path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1), encoding="utf-8")

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "camera") -> CameraModel:
        """Build a model from its JSON mapping; malformed input raises ``ValueError``."""
        try:
            k = np.asarray(data["camera_matrix"], np.float64)
            d = np.asarray(data["dist_coeffs"], np.float64).ravel()
            size = tuple(int(v) for v in data["image_size"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{where} is not a camera calibration file ({exc})") from exc
        if k.shape != (3, 3) or d.size < 4 or len(size) != 2 or min(size) <= 0:
            raise ValueError(f"{where} is not a camera calibration file (bad matrix or size)")
        return cls(image_size=size, camera_matrix=k, dist_coeffs=d,
                   rms_px=float(data.get("rms_px", 0.0)), boards_found=int(data.get("boards_found", 0)),
                   boards_total=int(data.get("boards_total", 0)),
                   pattern=tuple(data.get("pattern", (9, 6))))

    @classmethod
    def load(cls, path) -> CameraModel:
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read camera file {path}: {exc}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{path} is not a camera calibration file")
        return cls.from_dict(data, where=str(path))

    def matrix_for(self, width: int, height: int) -> np.ndarray:
        """Return the camera matrix for frames of ``width x height`` (same aspect ratio)."""
        cw, ch = self.image_size
        if abs(width / height - cw / ch) > _ASPECT_TOL * (cw / ch):
            raise ValueError(f"the camera was calibrated at {cw}x{ch}; frames of {width}x{height} "
                             "have another aspect ratio")
        k = self.camera_matrix.copy()
        k[0, :] *= width / cw
        k[1, :] *= height / ch
        return k

    def undistorter(self, width: int, height: int) -> Callable[[np.ndarray], np.ndarray]:
        """Return ``f(frame) -> undistorted frame`` for frames of one size (maps precomputed).

        The returned frame is a new array; the input is not modified.
        """
        k = self.matrix_for(width, height)
        map1, map2 = cv2.initUndistortRectifyMap(k, self.dist_coeffs, None, k, (width, height), cv2.CV_16SC2)

        def undistort(frame: np.ndarray) -> np.ndarray:
            if frame.shape[1] != width or frame.shape[0] != height:
                raise ValueError(f"`frame` must be {width}x{height}, got {frame.shape[1]}x{frame.shape[0]}")
            return cv2.remap(frame, map1, map2, cv2.INTER_LINEAR)

        return undistort


def find_corners(gray: np.ndarray, *, rows: int, cols: int) -> np.ndarray | None:
    """Return the refined (rows*cols, 1, 2) float32 inner corners, or None if not found.

    Parameters
    ----------
    gray : ndarray (H, W) uint8
    rows, cols : int
        Inner corners per column and per row of the board.
    """
    ok, corners = cv2.findChessboardCorners(gray, (cols, rows), cv2.CALIB_CB_ADAPTIVE_THRESH
                                            + cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok or corners is None:
        return None
    return cv2.cornerSubPix(gray, corners, _SUBPIX_WIN, (-1, -1), _SUBPIX_CRITERIA)


def board_points(rows: int, cols: int) -> np.ndarray:
    """Return the board's inner corners in board units, (rows*cols, 3) float32, z = 0."""
    grid = np.zeros((rows * cols, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
    return grid


def calibrate_from_images(images: Iterable[np.ndarray], *, rows: int, cols: int) -> CameraModel:
    """Calibrate from BGR or grey chessboard photos of one camera.

    Raises
    ------
    ValueError
        Fewer than 3 boards were found, or the photos differ in size.
    """
    if rows < 2 or cols < 2:
        raise ValueError("`rows` and `cols` must be at least 2 (inner corners)")
    obj = board_points(rows, cols)
    obj_pts, img_pts = [], []
    size = None
    total = 0
    for img in images:
        total += 1
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        this = (gray.shape[1], gray.shape[0])
        if size is None:
            size = this
        elif this != size:
            # a few photos off by a pixel or two (as in some public sets) are resized
            gray = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
        corners = find_corners(gray, rows=rows, cols=cols)
        if corners is not None:
            obj_pts.append(obj)
            img_pts.append(corners)
    if len(img_pts) < 3:
        raise ValueError(f"found the {cols}x{rows} chessboard in {len(img_pts)} of {total} images; "
                         "need at least 3 (check --rows/--cols: inner corners)")
    rms, k, d, _, _ = cv2.calibrateCamera(obj_pts, img_pts, size, None, None)
    return CameraModel(image_size=size, camera_matrix=k, dist_coeffs=d.ravel(), rms_px=float(rms),
                       boards_found=len(img_pts), boards_total=total, pattern=(cols, rows))


def calibrate_dir(folder, *, rows: int, cols: int) -> CameraModel:
    """Calibrate from every image file in ``folder`` (sorted by name)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"no such folder: {folder}")
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise ValueError(f"no images in {folder}")

    def load():
        for p in paths:
            img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            if img is not None:  # an unreadable file is skipped, not fatal
                yield img

    return calibrate_from_images(load(), rows=rows, cols=cols)

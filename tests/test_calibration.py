"""Calibration: chessboards rendered through a known camera, and the shared CarND shots."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from lane.geometry.calibration import CameraModel, calibrate_dir, calibrate_from_images

ROOT = Path(__file__).resolve().parent.parent
ROWS, COLS = 5, 7            # inner corners
SQUARE = 1.0                 # board units per square
SIZE = (640, 480)
K_TRUE = np.array([[560.0, 0, 322.0], [0, 560.0, 236.0], [0, 0, 1]])
DIST_TRUE = np.array([-0.25, 0.08, 0.0, 0.0, 0.0])


def render_board(rvec, tvec, *, size=SIZE, k=K_TRUE, dist=DIST_TRUE) -> np.ndarray:
    """Ray-cast a (ROWS+1)x(COLS+1)-square chessboard seen through a distorting camera.

    Each output pixel is undistorted to a viewing ray, intersected with the board plane
    z = 0 (board frame) and coloured by its square, so corners follow exactly from the
    camera. 2x supersampling smooths the edges.
    """
    ss = 2
    w, h = size
    u, v = np.meshgrid((np.arange(w * ss) + 0.5) / ss - 0.5, (np.arange(h * ss) + 0.5) / ss - 0.5)
    pts = np.stack([u.ravel(), v.ravel()], 1).astype(np.float64)[:, None, :]
    norm = cv2.undistortPointsIter(pts, k, dist, None, None,
                                   (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-6))[:, 0, :]
    rays = np.concatenate([norm, np.ones((len(norm), 1))], 1)           # camera frame
    r, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
    t = np.asarray(tvec, np.float64).reshape(3)
    # board frame: X = R^T (s*ray - t); z_board = 0 -> s = (R^T t)_z / (R^T ray)_z
    rt_ray = rays @ r            # rows: (R^T ray)^T
    rt_t = r.T @ t
    s = rt_t[2] / rt_ray[:, 2]
    xb = s * rt_ray[:, 0] - rt_t[0]
    yb = s * rt_ray[:, 1] - rt_t[1]
    # squares indexed from the board's outer corner one square before the first inner corner
    i, j = np.floor(xb / SQUARE + 1), np.floor(yb / SQUARE + 1)
    inside = (s > 0) & (i >= 0) & (i <= COLS) & (j >= 0) & (j <= ROWS)
    black = inside & ((i + j) % 2 == 0)
    img = np.full(len(xb), 235, np.float32)           # white paper around the board
    img[black] = 25
    img = img.reshape(h * ss, w * ss)
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA).astype(np.uint8)


POSES = [((0.10, -0.20, 0.00), (-3.0, -2.0, 12.0)), ((-0.25, 0.30, 0.10), (-3.5, -2.0, 11.0)),
         ((0.35, 0.05, -0.05), (-2.5, -2.5, 13.0)), ((-0.10, -0.40, 0.20), (-4.0, -1.5, 12.5)),
         ((0.30, 0.35, 0.00), (-3.0, -2.5, 10.5)), ((0.00, 0.00, 0.30), (-2.0, -3.0, 14.0)),
         ((-0.35, -0.10, -0.15), (-3.2, -1.8, 11.5)), ((0.15, 0.45, 0.05), (-4.5, -2.0, 12.0))]


@pytest.fixture(scope="module")
def boards(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("boards")
    for n, (rvec, tvec) in enumerate(POSES):
        cv2.imwrite(str(folder / f"board{n:02d}.png"), render_board(rvec, tvec))
    cv2.imwrite(str(folder / "blank.png"), np.full((SIZE[1], SIZE[0]), 128, np.uint8))
    (folder / "notes.txt").write_text("not an image")
    return folder


def test_recovers_the_rendering_camera(boards):
    model = calibrate_dir(boards, rows=ROWS, cols=COLS)
    assert (model.boards_found, model.boards_total) == (len(POSES), len(POSES) + 1)
    assert model.image_size == SIZE and model.pattern == (COLS, ROWS)
    assert model.rms_px < 0.5
    k = model.camera_matrix
    assert k[0, 0] == pytest.approx(560.0, rel=0.02) and k[1, 1] == pytest.approx(560.0, rel=0.02)
    assert k[0, 2] == pytest.approx(322.0, abs=6) and k[1, 2] == pytest.approx(236.0, abs=6)
    assert model.dist_coeffs[0] == pytest.approx(-0.25, abs=0.05)


def test_undistort_straightens_the_board_edges(boards):
    model = calibrate_dir(boards, rows=ROWS, cols=COLS)
    undistort = model.undistorter(*SIZE)
    rvec, tvec = POSES[3]
    # corners of the distorted image lie on a curve; after undistortion on straight rows
    obj = np.zeros((ROWS * COLS, 3), np.float32)
    obj[:, :2] = np.mgrid[0:COLS, 0:ROWS].T.reshape(-1, 2)
    img = render_board(rvec, tvec)
    found, before = cv2.findChessboardCorners(img, (COLS, ROWS))
    found2, after = cv2.findChessboardCorners(undistort(img), (COLS, ROWS))
    assert found and found2

    def bow(c):  # largest distance of a row's middle corner from its end-to-end chord
        c = c.reshape(ROWS, COLS, 2)
        worst = 0.0
        for row in c:
            a, b, m = row[0], row[-1], row[COLS // 2]
            u, q = b - a, m - a
            d = abs(u[0] * q[1] - u[1] * q[0]) / np.linalg.norm(u)
            worst = max(worst, d)
        return worst

    assert bow(before) > 1.0 and bow(after) < 0.5


def test_model_round_trips_and_scales_to_the_same_aspect(tmp_path, boards):
    model = calibrate_dir(boards, rows=ROWS, cols=COLS)
    path = tmp_path / "cam.json"
    model.save(path)
    again = CameraModel.load(path)
    assert np.allclose(again.camera_matrix, model.camera_matrix)
    assert json.loads(path.read_text())["schema_version"] == 1
    half = again.matrix_for(320, 240)
    assert half[0, 0] == pytest.approx(model.camera_matrix[0, 0] / 2)
    out = again.undistorter(320, 240)(np.zeros((240, 320, 3), np.uint8))
    assert out.shape == (240, 320, 3)
    with pytest.raises(ValueError, match="calibrated at 640x480; frames of 1280x720 have another aspect"):
        again.undistorter(1280, 720)


@pytest.mark.parametrize("content, message", [
    ("{}", "is not a camera calibration file"),
    ("[1, 2]", "is not a camera calibration file"),
    ('{"camera_matrix": [[1, 0], [0, 1]], "dist_coeffs": [0, 0, 0, 0], "image_size": [4, 3]}',
     "bad matrix or size"),
    ("not json", "cannot read camera file"),
])
def test_bad_camera_files(tmp_path, content, message):
    path = tmp_path / "cam.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=message):
        CameraModel.load(path)


def test_too_few_boards_is_a_clear_error():
    blank = [np.full((120, 160), 128, np.uint8)] * 4
    with pytest.raises(ValueError, match=r"found the 9x6 chessboard in 0 of 4 images; need at least 3"):
        calibrate_from_images(blank, rows=6, cols=9)


def test_calibrate_command(boards, tmp_path):
    out = tmp_path / "camera.json"
    proc = subprocess.run([sys.executable, "-m", "lane", "calibrate", str(boards), "--rows", str(ROWS),
                           "--cols", str(COLS), "--out", str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert f"chessboard found in {len(POSES)} of {len(POSES) + 1} images" in proc.stdout
    assert CameraModel.load(out).boards_found == len(POSES)


def test_shared_carnd_chessboards(shared_data):
    model = calibrate_dir(shared_data / "images" / "carnd_advanced" / "camera_cal", rows=6, cols=9)
    assert (model.boards_found, model.boards_total) == (17, 20)
    assert model.image_size == (1280, 720)
    assert model.rms_px < 1.5
    assert model.dist_coeffs[0] < -0.1  # visible barrel distortion of that camera
    assert math.isfinite(model.camera_matrix[0, 0])


def test_camera_option_undistorts_video_frames(boards, tmp_path):
    from lane.annotate import annotate_video
    from lane.config import HudConfig, LaneConfig
    from tests.media import make_clip

    camera = tmp_path / "cam.json"
    calibrate_dir(boards, rows=ROWS, cols=COLS).save(camera)
    clip = make_clip(tmp_path / "clip.mp4", size=(320, 240), frames=3)
    config = LaneConfig(hud=HudConfig(inset=False))
    plain, fixed = tmp_path / "plain.mp4", tmp_path / "fixed.mp4"
    annotate_video(clip, plain, config=config)
    summary = annotate_video(clip, fixed, config=config, camera=camera)
    assert summary["processing"]["camera"] == camera.name   # the file name only: no server paths in results

    def first_frame(path):
        from lane.io.video import FrameReader, probe_video

        with FrameReader(path, probe_video(path)) as reader:
            for _, frame in reader:
                return frame.copy()

    a, b = first_frame(plain), first_frame(fixed)
    # barrel distortion removed: the corners move, the centre stays (the panel covers the top)
    assert np.abs(a[-20:, :20].astype(int) - b[-20:, :20]).mean() > 5
    assert np.abs(a[110:130, 150:170].astype(int) - b[110:130, 150:170]).mean() < 12

"""Image conditions: parsing, what each one does to a frame, and ``eval --conditions``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lane.__main__ import main
from lane.evaluation.conditions import DEFAULT_SUITE, KINDS, parse_condition
from tests.synthetic import SyntheticRoad, draw_road


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    base = SyntheticRoad(width_px=320, height_px=180, supersample=1)
    return [draw_road(base), draw_road(base.with_(width_px=640, height_px=360))]


def test_parse_names_kinds_and_parameters():
    c = parse_condition("night=exposure:stops=-3")
    assert (c.name, c.kind, dict(c.params)) == ("night", "exposure", {"stops": -3.0})
    plain = parse_condition("blur")
    assert plain.kind == "blur" and dict(plain.params) == KINDS["blur"][1] and plain.name == plain.spec
    assert parse_condition(plain.spec) == plain                     # spec round-trips
    with pytest.raises(ValueError, match="unknown condition kind 'fog'"):
        parse_condition("fog:amount=1")
    with pytest.raises(ValueError, match="`depth=2` is not one of amount=..., airlight=..."):
        parse_condition("haze:depth=2")
    with pytest.raises(ValueError, match="`quality` must be a number"):
        parse_condition("jpeg:quality=high")


def test_the_default_suite_covers_the_documented_conditions():
    names = [c.name for c in DEFAULT_SUITE]
    for wanted in ("darker", "over-exposed", "haze", "colour cast", "blur", "motion blur", "sensor noise",
                   "heavy JPEG", "low-res upscaled", "JPEG 95"):
        assert wanted in names


def test_each_condition_changes_the_frame_the_way_it_says(frames):
    f = frames[0].astype(np.float64)

    def run(spec, frame=frames[0], **kw):
        return parse_condition(spec).apply(frame, **kw).astype(np.float64)

    assert np.array_equal(run("exposure:stops=0"), f)
    assert run("exposure:stops=-1.5").mean() < 0.75 * f.mean()
    bright = run("exposure:stops=1.5")
    assert bright.mean() > 1.3 * f.mean() and (bright == 255).mean() > (f == 255).mean()
    hazy = run("haze:amount=0.5,airlight=0.9")
    assert hazy.std() == pytest.approx(0.5 * f.std(), rel=0.05)
    warm = run("cast:r=1.2,g=1,b=0.7")
    assert warm[..., 0].mean() < 0.75 * f[..., 0].mean() and warm[..., 2].mean() > f[..., 2].mean()
    assert np.abs(np.diff(run("blur:sigma=0.01"), axis=1)).mean() < 0.6 * np.abs(np.diff(f, axis=1)).mean()
    # horizontal motion blur smooths along rows, barely down columns
    moved = run("motion:length=0.05,angle=0")
    assert np.abs(np.diff(moved, axis=1)).mean() < 0.6 * np.abs(np.diff(f, axis=1)).mean()
    noisy = run("noise:sigma=8")
    assert (noisy - f).std() == pytest.approx(8, rel=0.15)
    assert np.abs(run("jpeg:quality=10") - f).mean() > np.abs(run("jpeg:quality=95") - f).mean()
    assert np.abs(run("lowres:scale=0.25") - f).mean() > np.abs(run("lowres:scale=0.9") - f).mean()
    shifted = run("shift:dx=1,dy=0")
    assert np.array_equal(shifted[:, 1:], f[:, :-1])


@pytest.mark.parametrize("width", [400, 1000])
def test_sizes_are_fractions_of_the_width(width):
    # a step edge blurred by sigma = 0.005 * width rises 10 % -> 90 % over 2.563 sigma
    step = np.zeros((21, width, 3), np.uint8)
    step[:, width // 2:] = 255
    row = parse_condition("blur:sigma=0.005").apply(step)[10, :, 0].astype(np.float64)
    rise = np.count_nonzero((row > 0.1 * 255) & (row < 0.9 * 255))
    assert rise == pytest.approx(2.563 * 0.005 * width, abs=1.5)
    # a one-pixel dot becomes a streak 0.02 * width long (odd, centred)
    dot = np.zeros((21, width, 3), np.uint8)
    dot[10, width // 2] = 255
    streak = parse_condition("motion:length=0.02,angle=0").apply(dot)[10, :, 0]
    assert np.count_nonzero(streak) == pytest.approx(0.02 * width, abs=1)


def test_noise_is_seeded_by_run_frame_and_index(frames):
    c = parse_condition("noise:sigma=5")
    a = c.apply(frames[0], seed=1, key="clip/1.jpg", index=0)
    assert np.array_equal(a, c.apply(frames[0], seed=1, key="clip/1.jpg", index=0))
    assert not np.array_equal(a, c.apply(frames[0], seed=2, key="clip/1.jpg", index=0))
    assert not np.array_equal(a, c.apply(frames[0], seed=1, key="clip/2.jpg", index=0))
    assert not np.array_equal(a, c.apply(frames[0], seed=1, key="clip/1.jpg", index=1))


def test_eval_conditions_prints_one_line_per_condition(tmp_path: Path, capsys):
    from tests.test_evaluate import synthetic_clip_labels, write_lines

    records = synthetic_clip_labels(tmp_path)
    labels = write_lines(tmp_path / "labels.json", [dict(r, lanes=[[-2] * len(r["h_samples"])]) for r in records])
    args = ["eval", str(labels), "--root", str(tmp_path), "--conditions", "clean=exposure:stops=0",
            "dark=exposure:stops=-2", "--seed", "3"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "seed 3" in out and "\nclean " in out and "\ndark " in out and "exposure:stops=-2" in out
    assert main([*args, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == ["clean", "dark"] and all(r["ego"]["frames"] == 0 for r in rows)
    assert main(["eval", str(labels), "--root", str(tmp_path), "--conditions", "fog"]) == 1
    assert "unknown condition kind 'fog'" in capsys.readouterr().err


def test_eval_conditions_verbose_prints_each_conditions_frames(tmp_path: Path, capsys):
    """``--verbose`` with ``--conditions`` lists every labelled frame under each condition
    (which frames a condition breaks), before the table; JSON keeps the frames only then."""
    from tests.test_evaluate import synthetic_clip_labels, write_lines

    records = synthetic_clip_labels(tmp_path)
    labels = write_lines(tmp_path / "labels.json", [dict(r, lanes=[[-2] * len(r["h_samples"])]) for r in records])
    args = ["eval", str(labels), "--root", str(tmp_path), "--conditions", "clean=exposure:stops=0",
            "dark=exposure:stops=-2"]
    assert main([*args, "--verbose"]) == 0
    out = capsys.readouterr().out
    head, table = out.split("TuSimple rule per image condition")
    for name, spec in (("clean", "exposure:stops=0"), ("dark", "exposure:stops=-2")):
        block = head.split(f"{name} ({spec})\n")[1].split("\n\n")[0].splitlines()
        assert block[0].split()[:2] == ["frame", "acc"]
        assert [line.split()[0] for line in block[1:]] == [r["raw_file"] for r in records]
    assert "\nclean " in table and "\ndark " in table
    assert main([*args, "--json"]) == 0
    assert all("frames" not in r for r in json.loads(capsys.readouterr().out))
    assert main([*args, "--json", "--verbose"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [[f["raw_file"] for f in r["frames"]] for r in rows] == [[r["raw_file"] for r in records]] * 2

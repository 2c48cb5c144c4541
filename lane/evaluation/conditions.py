"""Image conditions real cameras produce, as seeded, parameterised perturbations.

Used by ``python -m lane eval ... --conditions`` to score the labelled frames under each
condition (every frame of a clip is perturbed, not just the labelled one). A condition is
written ``KIND[:key=value,...]`` or ``NAME=KIND[:key=value,...]``; sizes are fractions
of the frame width, so a condition means the same at any resolution.

Kinds (defaults in brackets):

``exposure:stops=S`` [-1.5]
    Exposure change in linear light (sRGB decoded, times 2**S, encoded, clipped): S < 0
    is an under-exposed (dark) frame, S > 0 an over-exposed one whose highlights saturate.
``haze:amount=A,airlight=L`` [0.45, 0.85]
    Fog / veiling glare: ``(1 - A) * frame + A * 255 * L``.
``cast:r=R,g=G,b=B`` [1.15, 1.0, 0.75]
    White-balance error: per-channel gains (defaults: warm, sodium-lamp-like).
``blur:sigma=F`` [0.0025]
    Defocus: Gaussian blur, sigma = F * width (3.2 px at 1280).
``motion:length=F,angle=D`` [0.012, 0]
    Motion blur along a line F * width long at D degrees from horizontal (camera shake).
``noise:sigma=S,shot=K`` [10, 0]
    Sensor noise: Gaussian per pixel and channel, sigma ``sqrt(S**2 + K * level)`` levels.
``jpeg:quality=Q`` [20]
    Re-encoded as JPEG at quality Q.
``lowres:scale=F`` [0.35]
    Down-scaled to F of its size (area) and up-scaled back (bilinear): a low-res camera.
``shift:dx=X,dy=Y`` [1, 0]
    Translated by whole pixels (edge replicated): nothing on the road moves.

``DEFAULT_SUITE`` is the set the project reports (``--conditions`` with no value).
Noise is seeded from ``seed``, the frame's path and its index in the clip, so a run is
repeatable and two frames never share a noise pattern.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

Params = tuple[tuple[str, float], ...]


def _srgb_lut(stops: float) -> np.ndarray:
    v = np.arange(256, dtype=np.float64) / 255.0
    lin = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4) * 2.0 ** stops
    lin = np.clip(lin, 0.0, 1.0)
    out = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    return np.clip(np.round(out * 255.0), 0, 255).astype(np.uint8)


def _exposure(frame: np.ndarray, rng: np.random.Generator, *, stops: float) -> np.ndarray:
    return cv2.LUT(frame, _srgb_lut(stops))


def _haze(frame: np.ndarray, rng: np.random.Generator, *, amount: float, airlight: float) -> np.ndarray:
    return cv2.addWeighted(frame, 1.0 - amount, np.full_like(frame, round(255 * airlight)), amount, 0.0)


def _cast(frame: np.ndarray, rng: np.random.Generator, *, r: float, g: float, b: float) -> np.ndarray:
    gains = np.array([b, g, r], dtype=np.float32)
    return np.clip(frame * gains, 0, 255).round().astype(np.uint8)


def _blur(frame: np.ndarray, rng: np.random.Generator, *, sigma: float) -> np.ndarray:
    s = max(sigma * frame.shape[1], 1e-3)
    return cv2.GaussianBlur(frame, (0, 0), s)


def _motion(frame: np.ndarray, rng: np.random.Generator, *, length: float, angle: float) -> np.ndarray:
    n = max(1, round(length * frame.shape[1])) | 1      # odd: the streak is centred on the pixel
    kernel = np.zeros((n, n), np.float32)
    c = n // 2
    dx, dy = math.cos(math.radians(angle)), -math.sin(math.radians(angle))
    for t in range(-c, c + 1):
        kernel[round(c + t * dy), round(c + t * dx)] += 1.0
    return cv2.filter2D(frame, -1, kernel / kernel.sum(), borderType=cv2.BORDER_REPLICATE)


def _noise(frame: np.ndarray, rng: np.random.Generator, *, sigma: float, shot: float) -> np.ndarray:
    f = frame.astype(np.float32)
    sd = np.sqrt(sigma ** 2 + shot * f) if shot > 0 else np.float32(sigma)
    return np.clip(f + rng.standard_normal(f.shape, dtype=np.float32) * sd, 0, 255).round().astype(np.uint8)


def _jpeg(frame: np.ndarray, rng: np.random.Generator, *, quality: float) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, round(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def _lowres(frame: np.ndarray, rng: np.random.Generator, *, scale: float) -> np.ndarray:
    h, w = frame.shape[:2]
    small = cv2.resize(frame, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def _shift(frame: np.ndarray, rng: np.random.Generator, *, dx: float, dy: float) -> np.ndarray:
    m = np.float32([[1, 0, round(dx)], [0, 1, round(dy)]])
    return cv2.warpAffine(frame, m, (frame.shape[1], frame.shape[0]), flags=cv2.INTER_NEAREST,
                          borderMode=cv2.BORDER_REPLICATE)


# kind -> (function, default parameters)
KINDS: dict[str, tuple[Callable[..., np.ndarray], dict[str, float]]] = {
    "exposure": (_exposure, {"stops": -1.5}),
    "haze": (_haze, {"amount": 0.45, "airlight": 0.85}),
    "cast": (_cast, {"r": 1.15, "g": 1.0, "b": 0.75}),
    "blur": (_blur, {"sigma": 0.0025}),
    "motion": (_motion, {"length": 0.012, "angle": 0.0}),
    "noise": (_noise, {"sigma": 10.0, "shot": 0.0}),
    "jpeg": (_jpeg, {"quality": 20.0}),
    "lowres": (_lowres, {"scale": 0.35}),
    "shift": (_shift, {"dx": 1.0, "dy": 0.0}),
}


@dataclass(frozen=True)
class Condition:
    """One named perturbation: a kind from ``KINDS`` and its parameters."""

    name: str
    kind: str
    params: Params

    @property
    def spec(self) -> str:
        """The condition written back as ``KIND:key=value,...``."""
        return self.kind + ":" + ",".join(f"{k}={v:g}" for k, v in self.params)

    def apply(self, frame: np.ndarray, *, seed: int = 0, key: str = "", index: int = 0) -> np.ndarray:
        """Return the perturbed copy of a BGR frame.

        Parameters
        ----------
        frame : ndarray (H, W, 3) uint8, BGR
        seed : int
            Run seed; with ``key`` (e.g. the frame's path) and ``index`` (its place in the
            clip) it seeds the noise, so runs repeat and frames differ.
        """
        rng = np.random.default_rng([seed, zlib.crc32(key.encode()), index])
        fn, _ = KINDS[self.kind]
        return fn(frame, rng, **dict(self.params))


def parse_condition(text: str) -> Condition:
    """Parse ``[NAME=]KIND[:key=value,...]``; unknown kinds and keys fail by name."""
    name, sep, rest = text.partition("=")
    if not sep or ":" in name:
        name, rest = "", text
    kind, _, args = rest.partition(":")
    kind = kind.strip()
    if kind not in KINDS:
        raise ValueError(f"unknown condition kind {kind!r} in {text!r}; kinds: {', '.join(KINDS)}")
    params = dict(KINDS[kind][1])
    for item in filter(None, (a.strip() for a in args.split(","))):
        key, eq, value = item.partition("=")
        if not eq or key not in params:
            raise ValueError(f"condition {text!r}: `{item}` is not one of {', '.join(f'{k}=...' for k in params)}")
        try:
            params[key] = float(value)
        except ValueError as exc:
            raise ValueError(f"condition {text!r}: `{key}` must be a number, got {value!r}") from exc
    cond = Condition(name.strip() or kind, kind, tuple(params.items()))
    return cond if name.strip() else Condition(cond.spec, kind, cond.params)


DEFAULT_SUITE: tuple[Condition, ...] = tuple(parse_condition(s) for s in (
    "clean=exposure:stops=0",
    "darker=exposure:stops=-1.5",
    "over-exposed=exposure:stops=1.5",
    "haze=haze:amount=0.45,airlight=0.85",
    "colour cast=cast:r=1.15,g=1.0,b=0.75",
    "blur=blur:sigma=0.0025",
    "motion blur=motion:length=0.012,angle=0",
    "sensor noise=noise:sigma=10,shot=0",
    "heavy JPEG=jpeg:quality=20",
    "low-res upscaled=lowres:scale=0.35",
    "JPEG 95=jpeg:quality=95",
))


__all__ = ["DEFAULT_SUITE", "KINDS", "Condition", "parse_condition"]

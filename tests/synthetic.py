"""Synthetic dash-cam frames of a road with known geometry, at any resolution.

A pinhole camera at ``camera_height_m`` above a flat road looks ahead, pitched down by
``pitch_rad``. Every image pixel below the horizon is ray-cast onto the road plane and
coloured asphalt or marking, so the picture follows exactly from the numbers in
:class:`SyntheticRoad` (no hand-placed pixel corners). Supersampling gives anti-aliased
markings.

Road model (metres, on the road plane; X to the right, Z forward from the camera)::

    lane centre  X_c(Z) = -offset_m + heading_rad * Z + 0.5 * curvature_per_m * Z**2
    left line    X_c(Z) - lane_width_m / 2
    right line   X_c(Z) + lane_width_m / 2

Signs match ``lane/result.py``: ``offset_m`` > 0 = vehicle right of the lane centre;
``curvature_per_m`` > 0 = road bends right; ``heading_rad`` > 0 = lane heads right.

Use::

    from tests.synthetic import SyntheticRoad, draw_road
    spec = SyntheticRoad(width_px=960, height_px=540, curvature_per_m=1 / 300)
    frame = draw_road(spec)                 # (540, 960, 3) uint8 BGR
    spec.vanishing_point()                  # image px of the straight-road vanishing point
    spec.line_x_at_rows(np.array([500.0]))  # image x of the ego lines at given rows

Lead vehicles (``vehicles=(Vehicle(distance_m=25.0),)``) are boxes standing on the road: a
rear face of body colour over a dark band (tyres and the shadow under the car) down to the
road, a darker rear window and two red tail lights; the road behind them is hidden. Their
distance is the road distance ``Z`` of the rear face, the quantity the pipeline reports.
``bend_at_m`` keeps the road straight up to that distance and bends it with
``curvature_per_m`` beyond (a road that starts to curve ahead).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

# BGR colours of the scene; values chosen like a grey asphalt day scene.
ASPHALT_BGR = (95, 95, 100)
WHITE_BGR = (225, 225, 225)
YELLOW_BGR = (40, 190, 230)
SKY_BGR = (200, 170, 140)
HOOD_BGR = (30, 30, 35)


@dataclass(frozen=True)
class Vehicle:
    """A car ahead: a box standing on the road (metres; lane -1 left, 0 ego, +1 right)."""

    distance_m: float                 # road distance Z of its rear face from the camera
    lane: int = 0                     # lane index relative to the ego lane
    shift_m: float = 0.0              # lateral offset from that lane's centre, > 0 right
    width_m: float = 1.8
    height_m: float = 1.45
    clearance_m: float = 0.3          # height of the dark band (tyres, shadow) under the body
    body_bgr: tuple = (70, 60, 55)
    lights_on: bool = False           # tail lights lit (night)
    shadow_m: float = 0.0             # its cast shadow on the road beside it, this wide (> 0 right, < 0 left)


@dataclass(frozen=True)
class Lamp:
    """A light source seen at night (not dimmed by ``scene_gain``): a bright disc with a glow.

    At (X, Z) metres on the road plane, ``up_m`` above it; ``radius_m`` of the disc (its
    image size follows the distance). ``up_m`` = 0 with ``flat`` draws a streak lying on the
    road (a reflection on a wet road), ``stretch`` times as long (in the image rows) as wide.
    """

    x_m: float
    z_m: float
    up_m: float = 0.6
    radius_m: float = 0.09
    bgr: tuple = (255, 255, 255)
    glow: float = 2.5                 # halo radius in disc radii (0: none)
    flat: bool = False
    stretch: float = 4.0


@dataclass(frozen=True)
class SyntheticRoad:
    """Everything that defines one synthetic frame.

    Sizes in px are the output frame; all scene geometry is metres/radians.
    """

    width_px: int = 1280
    height_px: int = 720
    offset_m: float = 0.0              # > 0: vehicle right of lane centre
    curvature_per_m: float = 0.0       # > 0: road bends right
    heading_rad: float = 0.0           # > 0: lane heads right of the camera axis
    lane_width_m: float = 3.7
    marking_width_m: float = 0.15
    left_style: str = "dashed"         # "solid" | "dashed" | "dots" | "none"
    right_style: str = "solid"
    left_colour: str = "yellow"        # "white" | "yellow"
    right_colour: str = "white"
    neighbour_lines: bool = True       # draw the outer lines of the adjacent lanes (dashed white)
    dash_length_m: float = 3.0         # US interstate: 10 ft dash
    dash_gap_m: float = 9.0            # US interstate: 30 ft gap
    dot_spacing_m: float = 1.2         # Botts' dots: one every ~4 ft
    road_bgr: tuple = (95, 95, 100)    # asphalt grey; e.g. (150, 155, 155) for concrete
    travelled_m: float = 0.0           # shifts the dash phase: use for moving sequences
    camera_height_m: float = 1.5
    focal_frac: float = 0.9            # focal length / frame width (square pixels)
    pitch_rad: float = -0.04           # < 0: vanishing point below centre, lane ~0.6 of the width at the bottom (like CarND)
    max_range_m: float = 120.0         # road beyond this fades into the horizon colour
    hood_frac: float = 0.0             # bottom fraction of the frame covered by a hood
    noise_sigma: float = 4.0           # asphalt texture noise, grey levels
    seed: int = 0
    supersample: int = 2
    bend_at_m: float | None = None     # straight up to here, then ``curvature_per_m`` (None: curved from the car)
    vehicles: tuple = ()               # ``Vehicle``s standing on the road
    scene_gain: float = 1.0            # < 1 darkens the whole scene (night), lit tail lights excepted
    headlight_reach_m: float = 0.0     # > 0 (night): our headlights light the road and cars, full up to here, ~1/Z^2 beyond
    lamps: tuple = ()                  # ``Lamp``s: street lights, oncoming headlights, reflections (night)

    def with_(self, **changes) -> SyntheticRoad:
        """Return a copy with some fields changed."""
        return replace(self, **changes)

    @property
    def focal_px(self) -> float:
        return self.focal_frac * self.width_px

    def vanishing_point(self) -> tuple[float, float]:
        """Return the image px (x, y) where straight road lines (heading 0) meet."""
        cx, cy = self.width_px / 2.0, self.height_px / 2.0
        return cx, cy - self.focal_px * math.tan(self.pitch_rad)

    def centre_x_m(self, z_m: np.ndarray) -> np.ndarray:
        """Lateral position (m) of the lane centre at distances ``z_m`` ahead."""
        z = np.asarray(z_m, dtype=np.float64)
        zc = z if self.bend_at_m is None else np.maximum(z - self.bend_at_m, 0.0)
        return -self.offset_m + self.heading_rad * z + 0.5 * self.curvature_per_m * zc**2

    def ground_from_image(self, u_px: np.ndarray, v_px: np.ndarray):
        """Ray-cast image px onto the road. Returns (X_m, Z_m, valid)."""
        f = self.focal_px
        cx, cy = self.width_px / 2.0, self.height_px / 2.0
        dx = (np.asarray(u_px, dtype=np.float64) - cx) / f
        dy = (np.asarray(v_px, dtype=np.float64) - cy) / f
        s, c = math.sin(self.pitch_rad), math.cos(self.pitch_rad)
        down = dy * c + s
        valid = down > 1e-6
        t = np.where(valid, self.camera_height_m / np.where(valid, down, 1.0), np.inf)
        x_m = t * dx
        z_m = t * (c - dy * s)
        return x_m, z_m, valid

    def image_from_ground(self, x_m: np.ndarray, z_m: np.ndarray, up_m: float | np.ndarray = 0.0):
        """Project points (X_m, Z_m) at ``up_m`` above the road to image px (u, v)."""
        f = self.focal_px
        cx, cy = self.width_px / 2.0, self.height_px / 2.0
        s, c = math.sin(self.pitch_rad), math.cos(self.pitch_rad)
        x = np.asarray(x_m, dtype=np.float64)
        y = self.camera_height_m - np.asarray(up_m, dtype=np.float64) + np.zeros_like(x)
        z = np.asarray(z_m, dtype=np.float64)
        yc = c * y - s * z
        zc = s * y + c * z
        return cx + f * x / zc, cy + f * yc / zc

    def line_x_at_rows(self, v_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image x (px) of the ego-left and ego-right line centres at image rows ``v_px``.

        Solved by fixed-point iteration on the row's ground distance (exact for a
        straight road, converges in a few steps for gentle curves). NaN above the horizon.
        """
        v = np.asarray(v_px, dtype=np.float64)
        out = []
        for side in (-0.5, 0.5):
            u = np.full_like(v, self.width_px / 2.0)
            for _ in range(20):
                _, z, valid = self.ground_from_image(u, v)
                x_line = self.centre_x_m(z) + side * self.lane_width_m
                u_new, _ = self.image_from_ground(x_line, z)
                u = np.where(valid, u_new, np.nan)
            out.append(u)
        return out[0], out[1]

    def bottom_lane_width_px(self) -> float:
        """Image px between the two ego lines at the lowest visible road row."""
        v = np.array([self.height_px * (1.0 - self.hood_frac) - 1.0])
        left, right = self.line_x_at_rows(v)
        return float(right[0] - left[0])


def _marking_mask(spec: SyntheticRoad, x_m, z_m, valid) -> tuple[np.ndarray, np.ndarray]:
    """Return boolean masks (white, yellow) of marking paint at ground points."""
    white = np.zeros(x_m.shape, dtype=bool)
    yellow = np.zeros(x_m.shape, dtype=bool)
    centre = spec.centre_x_m(np.where(valid, z_m, 0.0))
    period = spec.dash_length_m + spec.dash_gap_m
    dash_on = np.mod(np.where(valid, z_m, 0.0) + spec.travelled_m, period) < spec.dash_length_m
    half_w = spec.marking_width_m / 2.0
    lines = [
        (-0.5, spec.left_style, spec.left_colour),
        (0.5, spec.right_style, spec.right_colour),
    ]
    if spec.neighbour_lines:
        lines += [(-1.5, "dashed", "white"), (1.5, "dashed", "white")]
    for k, style, colour in lines:
        if style == "none":
            continue
        near = np.abs(x_m - (centre + k * spec.lane_width_m)) < half_w
        paint = near & valid & (z_m < spec.max_range_m)
        if style == "dashed":
            paint &= dash_on
        elif style == "dots":
            # Raised pavement markers (Botts' dots): 10 cm round, every 1.2 m
            zz = np.mod(np.where(valid, z_m, 0.0) + spec.travelled_m, spec.dot_spacing_m)
            paint &= zz < spec.marking_width_m
        if colour == "yellow":
            yellow |= paint
        else:
            white |= paint
    return white, yellow


def light_level(spec: SyntheticRoad, z_m):
    """Brightness factor of a surface at road distance ``z_m``: ``scene_gain``, plus our own
    headlights when ``headlight_reach_m`` > 0 (full up to the reach, falling as 1/Z^2 beyond)."""
    z = np.asarray(z_m, dtype=np.float64)
    g = spec.scene_gain
    if spec.headlight_reach_m <= 0:
        return np.full_like(z, g)
    lit = np.clip((spec.headlight_reach_m / np.maximum(z, 1e-3)) ** 2, 0.0, 1.0)
    return g + (1.0 - g) * lit


def _draw_lamp(img: np.ndarray, spec: SyntheticRoad, lamp: Lamp, ss: int) -> None:
    """Add one lamp (disc plus glow) to the supersampled float image (in place)."""
    if lamp.z_m <= 1.0:
        return
    u, v = spec.image_from_ground(np.array([lamp.x_m]), np.array([lamp.z_m]), lamp.up_m)
    r = lamp.radius_m * spec.focal_px / lamp.z_m * ss
    c = (int(round(u[0] * ss)), int(round(v[0] * ss)))
    axes = (max(1, round(r)), max(1, round(r * (lamp.stretch if lamp.flat else 1.0))))
    h, w = img.shape[:2]
    if not (0 <= c[0] < w and 0 <= c[1] < h):
        return                        # out of view (a street light passing overhead)
    if lamp.glow > 0:   # the halo on a patch around the lamp only (a full-frame blur per lamp is slow)
        ga = (max(1, round(axes[0] * lamp.glow)), max(1, round(axes[1] * lamp.glow)))
        k = 2 * ga[0] + 1
        pad = ga[1] + k
        x0, y0 = max(0, c[0] - pad), max(0, c[1] - pad)
        x1, y1 = min(w, c[0] + pad + 1), min(h, c[1] + pad + 1)
        if x1 > x0 and y1 > y0:
            halo = np.zeros((y1 - y0, x1 - x0), np.float32)
            cv2.ellipse(halo, (c[0] - x0, c[1] - y0), ga, 0, 0, 360, 1.0, -1)
            halo = cv2.GaussianBlur(halo, (k, k), 0) * 0.6
            img[y0:y1, x0:x1] += halo[..., None] * np.asarray(lamp.bgr, np.float32)[None, None, :]
    cv2.ellipse(img, c, axes, 0, 0, 360, tuple(float(x) for x in lamp.bgr), -1)   # supersampled: no AA needed


def vehicle_box(spec: SyntheticRoad, car: Vehicle) -> tuple[float, float, float, float]:
    """Image box (x0, y0, x1, y1) px of a vehicle's rear face; y1 is its road contact row."""
    xc = float(spec.centre_x_m(car.distance_m)) + car.lane * spec.lane_width_m + car.shift_m
    xs = np.array([xc - car.width_m / 2, xc + car.width_m / 2])
    u, v_low = spec.image_from_ground(xs, np.full(2, car.distance_m), 0.0)
    _, v_top = spec.image_from_ground(xs, np.full(2, car.distance_m), car.height_m)
    return float(u[0]), float(v_top.min()), float(u[1]), float(v_low.max())


def _draw_vehicle(img: np.ndarray, spec: SyntheticRoad, car: Vehicle, ss: int) -> None:
    """Paint one vehicle's rear face onto the supersampled float image (in place)."""
    xc = float(spec.centre_x_m(car.distance_m)) + car.lane * spec.lane_width_m + car.shift_m
    z = car.distance_m

    def rect(x0, x1, up0, up1, colour):
        xs = np.array([x0, x1, x1, x0])
        ups = np.array([up0, up0, up1, up1])
        u, v = spec.image_from_ground(xs, np.full(4, z), ups)
        pts = np.round(np.column_stack([u, v]) * ss * 16).astype(np.int32)
        cv2.fillConvexPoly(img, pts, colour, cv2.LINE_AA, shift=4)

    half = car.width_m / 2
    g = spec.scene_gain
    lit = float(light_level(spec, z))                         # its rear face in our headlights (night)
    dim = lambda bgr, k=lit: tuple(float(c) * k for c in bgr)  # noqa: E731
    rect(xc - half, xc + half, 0.0, car.clearance_m, tuple(float(c) * g for c in (18, 18, 20)))   # under the car: unlit
    rect(xc - half, xc + half, car.clearance_m, car.height_m, dim(car.body_bgr))
    rect(xc - 0.8 * half, xc + 0.8 * half, 0.65 * car.height_m, 0.92 * car.height_m, dim((35, 35, 40)))
    lamp = (70, 70, 255) if car.lights_on else dim((30, 30, 170))
    for side in (-1, 1):
        x_out = xc + side * 0.95 * half
        x_in = xc + side * 0.7 * half
        rect(min(x_out, x_in), max(x_out, x_in), 0.5 * car.height_m, 0.6 * car.height_m, lamp)


def _draw_cast_shadow(img: np.ndarray, spec: SyntheticRoad, car: Vehicle, ss: int) -> None:
    """Darken the road beside a car where its body shadows it (``shadow_m`` wide, 4 m long)."""
    xc = float(spec.centre_x_m(car.distance_m)) + car.lane * spec.lane_width_m + car.shift_m
    edge = xc + math.copysign(car.width_m / 2, car.shadow_m)
    xs = np.array([edge, edge + car.shadow_m, edge + car.shadow_m, edge])
    zs = car.distance_m + np.array([0.0, 0.0, 4.0, 4.0])
    u, v = spec.image_from_ground(xs, zs)
    pts = np.round(np.column_stack([u, v]) * ss * 16).astype(np.int32)
    mask = np.zeros(img.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, pts, 255, cv2.LINE_AA, shift=4)
    img *= (1.0 - 0.6 * mask.astype(np.float32) / 255.0)[..., None]


def draw_road(spec: SyntheticRoad) -> np.ndarray:
    """Render one frame.

    Parameters
    ----------
    spec : SyntheticRoad

    Returns
    -------
    frame : ndarray (height_px, width_px, 3) uint8, BGR
    """
    ss = max(1, int(spec.supersample))
    w, h = spec.width_px * ss, spec.height_px * ss
    img = np.empty((h, w, 3), dtype=np.float32)
    img[:] = SKY_BGR
    # Only rows below the horizon see the road: ray-cast those alone (half the work).
    horizon_y = spec.vanishing_point()[1] - abs(spec.heading_rad) * spec.focal_px
    first = int(np.clip(np.floor(horizon_y * ss), 0, h))
    u = (np.arange(w, dtype=np.float64) + 0.5) / ss
    v = (np.arange(first, h, dtype=np.float64) + 0.5) / ss
    uu, vv = np.meshgrid(u, v)
    x_m, z_m, valid = spec.ground_from_image(uu, vv)
    white, yellow = _marking_mask(spec, x_m, z_m, valid)
    # Far road fades into the horizon colour so the horizon is not a hard synthetic edge.
    fade = np.clip(np.where(valid, z_m, np.inf) / spec.max_range_m, 0.0, 1.0)[..., None]
    road = np.asarray(spec.road_bgr, np.float32) * (1 - fade) + np.asarray(SKY_BGR, np.float32) * fade
    low = np.where(valid[..., None], road, img[first:])
    low[white] = WHITE_BGR
    low[yellow] = YELLOW_BGR
    img[first:] = low
    if spec.headlight_reach_m > 0:
        rows = np.where(valid, light_level(spec, np.where(valid, z_m, 1e3)), spec.scene_gain).astype(np.float32)
        img[first:] *= rows[..., None]
        img[:first] *= spec.scene_gain
    elif spec.scene_gain != 1.0:
        img *= spec.scene_gain
    for car in spec.vehicles:
        if car.shadow_m and car.distance_m > 1.0:
            _draw_cast_shadow(img, spec, car, ss)
    for car in sorted(spec.vehicles, key=lambda c: -c.distance_m):   # far first: near ones occlude
        if car.distance_m > 1.0:
            _draw_vehicle(img, spec, car, ss)
    for lamp in spec.lamps:
        _draw_lamp(img, spec, lamp, ss)
    if spec.lamps:
        np.minimum(img, 255.0, out=img)   # a lamp saturates the sensor
    out = cv2.resize(img, (spec.width_px, spec.height_px), interpolation=cv2.INTER_AREA)
    rng = np.random.default_rng(spec.seed)
    out += rng.normal(0.0, spec.noise_sigma, size=out.shape[:2])[..., None].astype(np.float32)
    if spec.hood_frac > 0:
        out[round(spec.height_px * (1.0 - spec.hood_frac)):] = HOOD_BGR
    return np.clip(out, 0, 255).astype(np.uint8)


def road_sequence(spec: SyntheticRoad, n_frames: int, *, speed_mps: float = 25.0, fps: float = 25.0):
    """Yield ``n_frames`` frames of the car driving along ``spec`` (dashes move)."""
    for i in range(n_frames):
        yield draw_road(spec.with_(travelled_m=spec.travelled_m + i * speed_mps / fps, seed=spec.seed + i))


def drive(spec: SyntheticRoad, n_frames: int, *, speed_mps, fps: float = 25.0, lead_distance_m=None, lead: Vehicle | None = None,
          lamps=None):
    """Yield ``(frame, truth)`` for a drive at changing speed behind a lead at changing distance.

    ``speed_mps`` and ``lead_distance_m`` are callables of time (s) or constants (None: no
    lead). The car's travel is the integral of its speed (dashes move by it); a bend at
    ``spec.bend_at_m`` comes nearer by it. ``truth`` holds ``time_s``, ``speed_mps``,
    ``travelled_m``, ``lead_distance_m`` (None when no lead) and ``bend_distance_m``.
    """
    spd = speed_mps if callable(speed_mps) else (lambda _t, v=speed_mps: v)
    dist = lead_distance_m if callable(lead_distance_m) or lead_distance_m is None else (lambda _t, d=lead_distance_m: d)
    travelled = spec.travelled_m
    for i in range(n_frames):
        t = i / fps
        if i:
            travelled += 0.5 * (spd(t - 1.0 / fps) + spd(t)) / fps   # trapezoid: exact for linear ramps
        d = None if dist is None else dist(t)
        bend = None if spec.bend_at_m is None else spec.bend_at_m - (travelled - spec.travelled_m)
        cars = () if d is None else (replace(lead or Vehicle(distance_m=d), distance_m=d),)
        extra = () if lamps is None else tuple(lamps(t, travelled - spec.travelled_m))
        frame = draw_road(spec.with_(travelled_m=travelled, seed=spec.seed + i, vehicles=cars + tuple(spec.vehicles),
                                     bend_at_m=bend, lamps=tuple(spec.lamps) + extra))
        yield frame, {"time_s": t, "speed_mps": spd(t), "travelled_m": travelled, "lead_distance_m": d,
                      "bend_distance_m": bend}


__all__ = ["Lamp", "SyntheticRoad", "Vehicle", "light_level", "draw_road", "drive", "road_sequence", "vehicle_box"]

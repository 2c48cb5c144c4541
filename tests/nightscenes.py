"""Night drives for the vehicle tests and bench (rendered with tests/synthetic.py).

A dark scene (``scene_gain``) lit by our own headlights (``headlight_reach_m``: the road and
a car's rear face bright near, black far), with the lights a night road has: street lights
that come nearer as we drive, oncoming headlights (white pairs in the left lane) and their
streaks on the road, reflections of our own headlights on a wet road, and red lights that
are not a car (a single one, a pair at different heights, a pair up on a gantry).
"""

from __future__ import annotations

from tests.synthetic import Lamp, SyntheticRoad, Vehicle

NIGHT = dict(scene_gain=0.12, headlight_reach_m=18.0, noise_sigma=3.0)
SODIUM_BGR = (90, 190, 255)
HEADLIGHT_BGR = (245, 250, 255)
RED_BGR = (60, 50, 255)


def night_road(**kw) -> SyntheticRoad:
    """A SyntheticRoad at night (changes on top of ``NIGHT``)."""
    return SyntheticRoad(**{**NIGHT, **kw})


def night_lead(**kw) -> Vehicle:
    """A lead car with its tail lights on."""
    return Vehicle(distance_m=kw.pop("distance_m", 20.0), lights_on=True, **kw)


def street_lights(spacing_m: float = 30.0, side_m: float = 7.5, height_m: float = 8.0):
    """A ``lamps`` callable for ``drive``: sodium lights on both sides every ``spacing_m``."""
    def lamps(_t: float, travelled: float):
        out = []
        first = spacing_m - travelled % spacing_m
        for k in range(8):
            z = first + k * spacing_m
            out += [Lamp(x_m=-side_m, z_m=z, up_m=height_m, radius_m=0.25, bgr=SODIUM_BGR, glow=3.0),
                    Lamp(x_m=side_m, z_m=z + spacing_m / 2, up_m=height_m, radius_m=0.25, bgr=SODIUM_BGR, glow=3.0)]
        return out
    return lamps


def oncoming(z_m: float, x_m: float = -3.7, spacing_m: float = 1.5) -> tuple[Lamp, ...]:
    """An oncoming car's two headlights (white) and their streaks on the road below them."""
    out = []
    for s in (-0.5, 0.5):
        out.append(Lamp(x_m=x_m + s * spacing_m, z_m=z_m, up_m=0.65, radius_m=0.12, bgr=HEADLIGHT_BGR, glow=3.0))
        if z_m > 12.0:
            out.append(Lamp(x_m=x_m + s * spacing_m, z_m=z_m - 4.0, up_m=0.0, radius_m=0.1, bgr=(150, 150, 160),
                            glow=0.0, flat=True, stretch=5.0))
    return tuple(out)


def wet_reflections(z_list=(9.0, 13.0, 21.0)) -> tuple[Lamp, ...]:
    """Our own headlights mirrored on a wet road: bright streaks on the road ahead."""
    return tuple(Lamp(x_m=x, z_m=z, up_m=0.0, radius_m=0.15, bgr=(170, 180, 190), glow=1.5, flat=True, stretch=3.0)
                 for z in z_list for x in (-0.6, 0.6))


def red_decoys() -> tuple[Lamp, ...]:
    """Red lights that are not a car ahead: one alone (3 m up), a pair at different heights, a pair on a gantry."""
    return (Lamp(x_m=2.5, z_m=35.0, up_m=3.0, radius_m=0.1, bgr=RED_BGR, glow=2.0),
            Lamp(x_m=-0.8, z_m=50.0, up_m=0.7, radius_m=0.1, bgr=RED_BGR, glow=2.0),
            Lamp(x_m=0.7, z_m=50.0, up_m=1.6, radius_m=0.1, bgr=RED_BGR, glow=2.0),
            Lamp(x_m=-0.75, z_m=60.0, up_m=6.0, radius_m=0.15, bgr=RED_BGR, glow=2.0),
            Lamp(x_m=0.75, z_m=60.0, up_m=6.0, radius_m=0.15, bgr=RED_BGR, glow=2.0))


__all__ = ["NIGHT", "night_lead", "night_road", "oncoming", "red_decoys", "street_lights", "wet_reflections"]

"""Built-in scenes, modelled on the three of the paper (Zhang et al., MM'19, Sec. 4).

Each scene is a frozen :class:`SceneParams`; :data:`SCENES` maps names to them.  A scene
fixes the flight (altitude, gimbal pitch, speed, turn), the camera, the terrain's ranges and
the population; the ``seed`` of :func:`eyesky.sim.simulate_flight` draws the layout inside
those ranges (where the slope and the plateau lie, the occluders, the paths, the texture).

Ranges camera -> object at the default 960×540, hfov 75°:
- ``campus``: 28 m, pitch -40°: 30-70 m (the >25 m bin).
- ``grass``: 13 m, pitch -55°: 13-22 m (10-25 m).
- ``basketball``: 8 m, pitch -35°: 8-30 m (the <=10 m bin in the lower third of the image).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class SceneParams:
    """One scene.  Angles in degrees, lengths in metres, speeds in m/s.

    ``style``: ground texture family (``campus``: lawns, paved paths, a road; ``grass``:
    meadow with trodden paths; ``court``: a basketball court on asphalt beside grass).
    ``ramp_deg``: range the slope angle is drawn from; ``ramp_side``: where the slope band
    lies w.r.t. the view (``ahead``: crossing the view, ``side``: beside the flight line).
    ``plateau_height_m``: range of the raised area's height.  ``near_fraction``: share of
    pedestrians that start in the lower image and walk along with the drone (close ranges).
    """

    name: str
    altitude_m: float
    mount_pitch_deg: float
    speed_mps: float
    turn_rate_deg_s: float
    home: tuple[float, float, float]
    n_pedestrians: int
    n_cars: int = 0
    n_buses: int = 0
    n_parked_cars: int = 0
    n_buildings: int = 0
    style: str = "grass"
    hfov_deg: float = 75.0
    mount_yaw_deg: float = 0.0
    ramp_deg: tuple[float, float] = (5.0, 12.0)
    ramp_length_m: tuple[float, float] = (14.0, 24.0)
    ramp_side: str = "ahead"
    plateau_height_m: tuple[float, float] = (0.8, 1.5)
    plateau_half_m: tuple[float, float] = (5.0, 9.0)
    near_fraction: float = 0.0
    texture_res_m: float = 0.05
    road: bool = False
    court: bool = False
    pedestrian_speed_mps: tuple[float, float] = (0.8, 1.7)
    car_speed_mps: tuple[float, float] = (4.0, 8.0)
    bus_speed_mps: tuple[float, float] = (3.5, 6.0)
    climb_rate_mps: float = 2.5
    sun_azimuth_deg: float = 135.0
    sun_elevation_deg: float = 50.0
    ground_pressure_offset_hpa: tuple[float, float] = (-8.0, 8.0)


SCENES: dict[str, SceneParams] = {
    "campus": SceneParams(
        name="campus",
        altitude_m=28.0,
        mount_pitch_deg=-40.0,
        speed_mps=3.0,
        turn_rate_deg_s=2.5,
        home=(40.42737, -86.91410, 187.0),
        n_pedestrians=14,
        n_cars=4,
        n_buses=1,
        n_parked_cars=2,
        n_buildings=2,
        style="campus",
        ramp_deg=(6.0, 10.0),
        plateau_height_m=(1.0, 2.0),
        plateau_half_m=(7.0, 11.0),
        texture_res_m=0.06,
        road=True,
    ),
    "grass": SceneParams(
        name="grass",
        altitude_m=13.0,
        mount_pitch_deg=-55.0,
        speed_mps=2.0,
        turn_rate_deg_s=3.0,
        home=(40.43410, -86.92010, 190.0),
        n_pedestrians=18,
        n_buildings=0,
        style="grass",
        ramp_deg=(5.0, 8.0),
        ramp_length_m=(16.0, 26.0),
        plateau_height_m=(0.6, 1.0),
        plateau_half_m=(5.5, 8.0),
        texture_res_m=0.035,
        pedestrian_speed_mps=(0.7, 1.6),
    ),
    "basketball": SceneParams(
        name="basketball",
        altitude_m=8.0,
        mount_pitch_deg=-35.0,
        speed_mps=2.0,
        turn_rate_deg_s=3.0,
        home=(40.42850, -86.91630, 188.0),
        n_pedestrians=16,
        n_buildings=1,
        style="court",
        ramp_deg=(8.0, 12.0),
        ramp_side="side",
        plateau_height_m=(0.6, 1.0),
        plateau_half_m=(5.0, 6.5),
        texture_res_m=0.03,
        court=True,
        pedestrian_speed_mps=(0.8, 2.2),
        near_fraction=0.3,
    ),
}


# Not in the paper: the campus busier, 30+ objects in view, for the speed figures.
SCENES["crowd"] = dataclasses.replace(
    SCENES["campus"],
    name="crowd",
    altitude_m=25.0,
    mount_pitch_deg=-45.0,
    speed_mps=2.5,
    n_pedestrians=30,
    n_cars=5,
    n_parked_cars=3,
)


def get_scene(name: str) -> SceneParams:
    """The built-in scene ``name`` (``ValueError`` naming the known ones otherwise)."""
    try:
        return SCENES[name]
    except KeyError:
        raise ValueError(f"unknown scene {name!r}; known: {', '.join(sorted(SCENES))}") from None

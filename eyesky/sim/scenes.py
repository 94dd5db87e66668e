"""Built-in scenes, modelled on the three of the paper (Zhang et al., MM'19, Sec. 4).

Each scene is a frozen :class:`SceneParams`; :data:`SCENES` maps names to them.  A scene
fixes the flight (altitude, gimbal pitch, speed, turn), the camera, the terrain's ranges and
the population; the ``seed`` of :func:`eyesky.sim.simulate_flight` draws the layout inside
those ranges (where the slope and the plateau lie, the occluders, the paths, the texture).

Ranges camera -> object at the default 960×540, hfov 75°:
- ``campus``: 28 m, pitch -40°: 30-70 m (the >25 m bin).
- ``grass``: 13 m, pitch -55°: 13-22 m (10-25 m).
- ``basketball``: 8 m, pitch -35°: 8-30 m (the <=10 m bin in the lower third of the image).

Test beds (not in the paper; issue 11: what an independent renderer showed eyesky gets wrong),
each with a :class:`BedLayout` and its own layout (:mod:`eyesky.sim.testbeds`):
- ``ramp``: a road that climbs a long 7° ramp, from 25 m, pitch -25°: vehicles 40-100 m away
  on the level part and on the ramp.
- ``plateau``: a paved plaza from 12 m, pitch -40°: a terrace step of 2-3 m and a ramp band up
  to an upper level of 2-3 m, people on every level.
- ``fastyaw``: a flat meadow from 8 m, pitch -40°, people walking; the drone swings its yaw
  at 160-200°/s peak, ±60-120° a swing.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class BedLayout:
    """What a test-bed scene draws instead of the paper scenes' layout.

    ``kind``: ``road_ramp`` (a road along the view that climbs the scene's ramp, a cross road
    on the level part, vehicles on both), ``plaza_terrace`` (a paved plaza with a steep
    terrace step of ``plateau_height_m`` and a ramp band rising as much, people on every
    level), ``flat_field`` (flat everywhere, people walking).  ``ramp_ahead_m``: range of the
    horizontal distance from the mid-video camera to where the ramp starts (``road_ramp``).
    ``step_edge_m``: width of the terrace's edge (smoothstep; its steepest slope is
    ``atan(1.5 · height / step_edge_m)``).  Yaw swings (all three zero: none): the vehicle
    yaws away from its course and back, each swing a raised-cosine yaw rate of peak
    ``yaw_swing_peak_deg_s`` [deg/s] turning ``yaw_swing_deg`` [deg], alternating in sign,
    ``yaw_swing_gap_s`` [s] from one's end to the next's start, the first starting
    ``yaw_swing_first_s`` [s] into the video (each range drawn per swing).
    """

    kind: Literal["road_ramp", "plaza_terrace", "flat_field"]
    ramp_ahead_m: tuple[float, float] = (50.0, 60.0)
    step_edge_m: float = 3.0
    yaw_swing_peak_deg_s: tuple[float, float] = (0.0, 0.0)
    yaw_swing_deg: tuple[float, float] = (0.0, 0.0)
    yaw_swing_gap_s: tuple[float, float] = (0.0, 0.0)
    yaw_swing_first_s: tuple[float, float] = (0.5, 1.5)

    @property
    def yaw_swings(self) -> bool:
        return self.yaw_swing_peak_deg_s[1] > 0.0 and self.yaw_swing_deg[1] > 0.0


@dataclass(frozen=True)
class SceneParams:
    """One scene.  Angles in degrees, lengths in metres, speeds in m/s.

    ``style``: ground texture family (``campus``: lawns, paved paths, a road; ``grass``:
    meadow with trodden paths; ``court``: a basketball court on asphalt beside grass).
    ``ramp_deg``: range the slope angle is drawn from; ``ramp_side``: where the slope band
    lies w.r.t. the view (``ahead``: crossing the view, ``side``: beside the flight line).
    ``plateau_height_m``: range of the raised area's height.  ``near_fraction``: share of
    pedestrians that start in the lower image and walk along with the drone (close ranges).
    ``testbed``: None for the paper scenes; a :class:`BedLayout` draws its own layout.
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
    testbed: BedLayout | None = None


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


# Test beds (issue 11), each shaped after a flight an independent renderer made.
SCENES["ramp"] = SceneParams(
    name="ramp",
    altitude_m=25.0,
    mount_pitch_deg=-25.0,
    speed_mps=2.0,
    turn_rate_deg_s=1.0,
    home=(40.43090, -86.91190, 186.0),
    n_pedestrians=8,
    n_cars=9,
    n_buses=1,
    n_parked_cars=5,
    n_buildings=2,
    style="campus",
    ramp_deg=(7.0, 7.0),
    ramp_length_m=(60.0, 80.0),
    texture_res_m=0.06,
    road=True,
    car_speed_mps=(3.0, 7.0),
    bus_speed_mps=(3.0, 5.0),
    testbed=BedLayout("road_ramp", ramp_ahead_m=(50.0, 60.0)),
)
SCENES["plateau"] = SceneParams(
    name="plateau",
    altitude_m=12.0,
    mount_pitch_deg=-40.0,
    speed_mps=1.5,
    turn_rate_deg_s=3.0,
    home=(40.42610, -86.91770, 188.0),
    n_pedestrians=24,
    style="campus",
    ramp_deg=(6.0, 9.0),
    plateau_height_m=(2.0, 3.0),
    plateau_half_m=(5.0, 8.0),
    texture_res_m=0.035,
    testbed=BedLayout("plaza_terrace", step_edge_m=3.0),
)
SCENES["fastyaw"] = SceneParams(
    name="fastyaw",
    altitude_m=8.0,
    mount_pitch_deg=-40.0,
    speed_mps=1.5,
    turn_rate_deg_s=0.0,
    home=(40.43520, -86.92240, 190.0),
    n_pedestrians=18,
    style="grass",
    texture_res_m=0.03,
    pedestrian_speed_mps=(0.7, 1.6),
    testbed=BedLayout(
        "flat_field",
        yaw_swing_peak_deg_s=(160.0, 200.0),
        yaw_swing_deg=(60.0, 120.0),
        yaw_swing_gap_s=(0.8, 2.0),
    ),
)


def get_scene(name: str) -> SceneParams:
    """The built-in scene ``name`` (``ValueError`` naming the known ones otherwise)."""
    try:
        return SCENES[name]
    except KeyError:
        raise ValueError(f"unknown scene {name!r}; known: {', '.join(sorted(SCENES))}") from None

"""The flight simulator: a drone's video, flight log and detections, with full ground truth.

    from eyesky.sim import simulate_flight
    sim = simulate_flight("out/campus", scene="campus", seed=0, frames=300)
    # out/campus/flight.yaml, frames/, telemetry.tlog, detections.txt, gt/

Scenes (``SCENES``): campus, grass, basketball (after Zhang et al., MM'19); crowd (busier:
30+ objects in view, for the speed figures); the test beds ramp (a road up a long 7° ramp
from 25 m), plateau (a plaza with a 2-3 m terrace step from 12 m) and fastyaw (a flat field
from 8 m, yaw swings past 150°/s), shaped after what an independent renderer showed.
"""

from eyesky.sim.flight import SimulatedFlight, simulate_flight
from eyesky.sim.scenes import SCENES, SceneParams, get_scene
from eyesky.sim.terrain import Plateau, Ramp, Terrain

__all__ = [
    "SCENES",
    "Plateau",
    "Ramp",
    "SceneParams",
    "SimulatedFlight",
    "Terrain",
    "get_scene",
    "simulate_flight",
]

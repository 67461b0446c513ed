"""Vision measurement of the line-cross sensor: stripes, holes, surface points, spheres (S, mm).

Frame S is the camera frame (origin at the projection centre, z along the optical axis toward
the scene, x along image columns, y along image rows). Every result carries a `Quality`; a failed
measurement has `ok` False, a `Reason` and no numbers.
"""

from station.vision.hole import HoleResult, measure_hole
from station.vision.quality import Quality, Reason
from station.vision.sensor import SensorModel, load_sensor_model
from station.vision.sphere import SphereResult, measure_spheres
from station.vision.stripes import Stripes, extract_stripes
from station.vision.surface import SurfaceResult, measure_surface_point

__all__ = [
    "HoleResult",
    "Quality",
    "Reason",
    "SensorModel",
    "SphereResult",
    "Stripes",
    "SurfaceResult",
    "extract_stripes",
    "load_sensor_model",
    "measure_hole",
    "measure_spheres",
    "measure_surface_point",
]

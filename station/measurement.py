"""One feature from one image: vision in S, the active calibration into W, the nominal compare.

Pure: the image, the sensor model, the feature and the sensor pose H_w_s (from whichever
calibration method the robot uses) in; a feature result (plain data, JSON-ready) out. A failed
vision measurement is NOT_MEASURED with its reason, never a number.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np

from station.features import Feature
from station.geometry import transform_points
from station.quality.thermal import Compensation, Temperatures
from station.vision.hole import HoleResult, measure_hole
from station.vision.sensor import SensorModel
from station.vision.surface import SurfaceResult, measure_surface_point

OK, NOK, NOT_MEASURED = "OK", "NOK", "NOT_MEASURED"


def not_measured(
    feature: Feature,
    reason: str,
    quality: dict[str, Any] | None = None,
    calibration: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The result of a feature that has no measured value, with the reason."""
    return {
        "id": feature.id,
        "name": feature.name,
        "kind": feature.kind,
        "robot": feature.robot,
        "posture": feature.posture,
        "status": NOT_MEASURED,
        "reason": reason,
        "measured_w_mm": None,
        "nominal_w_mm": list(feature.nominal_mm),
        "deviation_w_mm": None,
        "deviation_normal_mm": None,
        "diameter_mm": None,
        "tolerance_mm": feature.tolerance_mm,
        "normal_tolerance_mm": feature.normal_tolerance_mm,
        "calibration": calibration,
        "quality": quality,
        "U95_mm": None,
    }


def _quality(q: Any) -> dict[str, Any]:
    d = asdict(q)
    d["reason"] = None if q.reason is None else str(q.reason)
    return d


def measure_feature(
    image: np.ndarray,
    sensor: SensorModel,
    feature: Feature,
    H_w_s: np.ndarray,
    calibration: dict[str, Any] | None,
) -> dict[str, Any]:
    """Measure `feature` in `image`, bring it into W with H_w_s and compare with its nominal.

    Holes are OK when the 3D deviation is within tolerance_mm and the deviation along the
    normal within normal_tolerance_mm; surface points when the deviation along the normal is
    within normal_tolerance_mm (their in-plane position is where the stripes cross, not a
    property of the part).
    """
    diameter = None
    r: HoleResult | SurfaceResult
    if feature.kind == "hole":
        assert feature.diameter_mm is not None
        r = measure_hole(image, sensor, feature.diameter_mm)
        if not r.ok:
            return not_measured(
                feature, f"{r.quality.reason}: {r.quality.detail}", _quality(r.quality), calibration
            )
        p_s, diameter = r.centre_s_mm, r.diameter_mm
    else:
        r = measure_surface_point(image, sensor)
        if not r.ok:
            return not_measured(
                feature, f"{r.quality.reason}: {r.quality.detail}", _quality(r.quality), calibration
            )
        p_s = r.point_s_mm
    p_w = transform_points(H_w_s, p_s)  # type: ignore[arg-type]  # set when r.ok
    result = not_measured(feature, "", _quality(r.quality), calibration)
    result.update(reason=None, diameter_mm=diameter, **compare(feature, p_w))
    return result


def compare(feature: Feature, p_w: np.ndarray) -> dict[str, Any]:
    """status, measured_w_mm, deviation_w_mm, deviation_normal_mm of a point measured in W."""
    dev = p_w - feature.nominal
    dev_n = float(dev @ np.array(feature.normal))
    within_n = abs(dev_n) <= feature.normal_tolerance_mm
    if feature.kind == "hole":
        ok = within_n and float(np.linalg.norm(dev)) <= feature.tolerance_mm
    else:
        ok = within_n
    return {
        "status": OK if ok else NOK,
        "measured_w_mm": p_w.tolist(),
        "deviation_w_mm": dev.tolist(),
        "deviation_normal_mm": dev_n,
    }


def at_reference(
    result: dict[str, Any], feature: Feature, comp: Compensation, temps: Temperatures
) -> dict[str, Any]:
    """The feature result with its `temperature` statement; when compensated, the measured point
    brought to the reference temperature (`measured_w_mm`, the deviations and the status from
    it; the point as measured in `measured_at_body_w_mm`)."""
    out = dict(result)
    statement = comp.statement(temps)
    out["temperature"] = statement
    if result.get("measured_w_mm") is None or not statement["compensated"]:
        if result.get("measured_w_mm") is None:
            out["temperature"] = {**statement, "compensated": False, "reason": "not measured"}
        return out
    assert temps.body_c is not None  # compensated
    p_body = np.asarray(result["measured_w_mm"], float)
    out["measured_at_body_w_mm"] = p_body.tolist()
    out.update(compare(feature, comp.to_reference(p_body, temps.body_c)))
    return out


def verdict(features: list[dict[str, Any]]) -> str:
    """NOK if any feature is NOK, INCOMPLETE if any is NOT_MEASURED, else OK."""
    statuses = {f["status"] for f in features}
    if NOK in statuses:
        return "NOK"
    if NOT_MEASURED in statuses:
        return "INCOMPLETE"
    return "OK"

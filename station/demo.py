"""`make demo`: the main job on the simulated station, as far as the station is built.

Today (foundation) this runs the geometry core on a simulated calibration chain: a tracker
measures body fiducials with datasheet noise, the registration recovers H_w_t, and the frame graph
composes sensor → target → tracker → body. It says so; the daemon issue turns it into the full
simulated station (Zenoh router, station-sim, stationd, calibration and three bodies).
"""

from __future__ import annotations

import numpy as np

from station.geometry import (
    FrameGraph,
    from_rpy,
    pose_difference,
    register_points,
    transform_points,
)

# Tracker MPE ±(15 µm + 6 µm/m); as a 1σ per axis we take MPE/2 (a common datasheet reading).
TRACKER_SIGMA_MM = 0.5 * (0.015 + 0.006 * 4.0)


def main() -> None:
    print("stationd demo — foundation stage: geometry core on a simulated calibration chain")
    print("(the daemon, devices and sim cell are not built yet; this is the most complete part)\n")
    rng = np.random.default_rng(2009)
    H_w_t_true = from_rpy(0.002, -0.001, np.radians(35.0), (3200.0, -1800.0, 400.0))
    fiducials_w = np.array(
        [[0, -800, 300], [4200, -800, 300], [4200, 800, 300], [0, 800, 300], [2100, 0, 1400.0]]
    )
    measured_t = transform_points(np.linalg.inv(H_w_t_true), fiducials_w)
    measured_t += rng.normal(0, TRACKER_SIGMA_MM, measured_t.shape)
    reg = register_points(measured_t, fiducials_w)
    print(f"H_w_t from {len(fiducials_w)} fiducials (tracker σ = {TRACKER_SIGMA_MM:.4f} mm/axis)")
    for i, r in enumerate(reg.residuals_mm):
        print(f"  fiducial F{i + 1}: residual {r:.4f} mm")
    dt, dr = pose_difference(reg.H_a_b, H_w_t_true)
    print(f"  RMS {reg.rms_mm:.4f} mm, condition {reg.condition:.2f}")
    print(f"  error against truth: {dt:.4f} mm, {dr * 3600:.2f} arcsec\n")

    graph = FrameGraph()
    graph.add("W", "T", reg.H_a_b)
    graph.add("T", "G", from_rpy(0.1, 0.2, 0.3, (1500.0, 300.0, 900.0)))
    graph.add("G", "S", from_rpy(0.0, np.pi / 2, 0.0, (0.0, 0.0, 120.0)))
    hole_s = np.array([1.5, -2.0, 200.0])
    print(f"chain {' <- '.join(graph.path('W', 'S'))}:")
    hole_w = transform_points(graph.transform("W", "S"), hole_s)
    print(f"  hole at {hole_s.tolist()} mm in S is at {hole_w.round(3).tolist()} mm in W")


if __name__ == "__main__":
    main()

"""Frame graph: chains by name and clear errors for missing links."""

import numpy as np
import pytest

from station.geometry import FrameGraph, GeometryError, compose, from_axis_angle, invert


def test_chain_sensor_target_tracker_body():
    H_w_t = from_axis_angle([0, 0, 0.3], [1000, 0, 0])
    H_t_g = from_axis_angle([0.1, 0, 0], [0, 2000, 0])
    H_g_s = from_axis_angle([0, 0.2, 0], [0, 0, 50])
    g = FrameGraph()
    g.add("W", "T", H_w_t)
    g.add("T", "G", H_t_g)
    g.add("G", "S", H_g_s)
    np.testing.assert_allclose(g.transform("W", "S"), compose(H_w_t, H_t_g, H_g_s), atol=1e-9)
    np.testing.assert_allclose(g.transform("S", "W"), invert(compose(H_w_t, H_t_g, H_g_s)))
    assert g.path("W", "S") == ["W", "T", "G", "S"]


def test_missing_link_is_named():
    g = FrameGraph()
    g.add("W", "T", np.eye(4))
    g.add("G", "S", np.eye(4))
    with pytest.raises(GeometryError, match="no chain from 'S' into 'W'"):
        g.transform("W", "S")
    with pytest.raises(GeometryError, match="unknown frame 'X'"):
        g.transform("W", "X")


def test_rejects_non_rigid_link():
    with pytest.raises(GeometryError, match="H_W_T"):
        FrameGraph().add("W", "T", np.diag([1.0, 1.0, -1.0, 1.0]))

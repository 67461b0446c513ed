"""The simulated world: truth operations agree with each other, seeding reproduces, errors."""

import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim_devices.sim_camera import SimLights
from sim_devices.world import BeamBlocked, World, WorldError
from sim_devices.world_config import load_world_config
from station.config import ConfigError
from station.features import Feature
from station.geometry import (
    compose,
    fit_sphere,
    invert,
    plane_basis,
    transform_points,
    transform_vectors,
    translation,
)
from station.kinematics.ik import ik
from station.kinematics.robot_model import load_robot_model
from station.sensorcal.board import load_board
from station.sensorcal.detect import detect_board
from station.tools.cell_layout import load_cell_layout
from station.tools.launch import switch_off_sensor_units
from station.tools.offline_programming import PostureError, make_programs, program_for
from station.vision.sensor import load_sensor_model

CONFIG = Path(__file__).resolve().parents[2] / "config"
WORLD = CONFIG / "sim" / "world.toml"


@pytest.fixture
def world() -> World:
    return World.from_file(WORLD)


def programs() -> list[dict]:
    return tomllib.loads((CONFIG / "sim" / "programs.toml").read_text())["postures"]


def test_smr_on_flange_is_true_fk_times_offset(world):
    q = np.radians([10.0, 20.0, -15.0, 5.0, -50.0, 30.0])
    world.move_robot("r2", q)
    r = world.robot("r2")
    dT = world.arm_temperature_c() - world.config.thermal.reference_c
    H_w_f = compose(r.truth.H_w_b, r.truth.H_b_f(r.q_link_rad, r.approach, dT))
    world.place_smr("flange", "r2")
    expected = transform_points(H_w_f, np.array(r.config.flange_smr_f_mm))
    np.testing.assert_allclose(world.smr_w(), expected, atol=1e-9)
    p_t, sigma = world.tracker_measure()
    assert np.linalg.norm(transform_points(world.H_w_t, p_t) - expected) < 6 * sigma[0]


def test_smr_in_target_nest_follows_the_target_on_the_robot(world):
    world.mount("r1", "target")
    world.place_smr("target_nest", "2")
    H_w_g = compose(world.H_w_k("r1"), world.H_k_g)
    np.testing.assert_allclose(
        world.smr_w(),
        transform_points(H_w_g, np.array(world.artefacts.target.nests_g_mm[2])),
        atol=1e-9,
    )
    world.place_smr()
    with pytest.raises(BeamBlocked):
        world.tracker_measure()


def test_gravity_bends_the_arm_down_and_not_joint_one(world):
    r = world.robot("r1")
    q = np.radians([0.0, 30.0, 0.0, 0.0, -60.0, 0.0])
    dq = r.truth.gravity_deflection_rad(q)
    # joint 1 is vertical up to the install tilt (hundredths of a degree): almost no torque
    assert abs(dq[0]) < 1e-6 < abs(dq[1])
    rigid = compose(r.truth.H_w_b, r.truth.frames(q)[-1])
    joints_only = compose(r.truth.H_w_b, r.truth.frames(q + dq)[-1])
    bent = compose(r.truth.H_w_b, r.truth.bent_frames(r.truth.frames(q + dq))[-1])
    assert joints_only[2, 3] < rigid[2, 3] - 0.05  # the flange sags by tenths of a millimetre
    # The links bend down too, by hundredths (EI of config/sim/world.toml: 0.02-0.07 mm).
    assert 0.01 < joints_only[2, 3] - bent[2, 3] < 0.1


def test_truth_terms_outside_the_model(world):
    """Transmission error, backlash and thermal drift: their size from the world file."""
    r = world.robot("r1")
    cfg = world.config
    q = np.radians([10.0, 20.0, -15.0, 5.0, -50.0, 30.0])
    te = np.degrees(r.truth.transmission_error_rad(q))
    bound = (
        4
        * np.hypot(
            cfg.transmission_error.first_harmonic_sigma_deg,
            cfg.transmission_error.second_harmonic_sigma_deg,
        )
        * np.sqrt(2)
    )
    assert 0 < np.max(np.abs(te)) < bound
    up = r.truth.link_angles_rad(q, np.ones(6))
    down = r.truth.link_angles_rad(q, -np.ones(6))
    np.testing.assert_allclose(
        np.degrees(down - up), 2 * np.array(cfg.backlash.half_width_deg), atol=1e-12
    )
    # The arm warms up over the shift; the cell temperature a PLC would report rises slowly.
    t0 = world.arm_temperature_c()
    world.advance_clock(3 * 3600.0)
    th = cfg.thermal
    assert world.cell_temperature_c() == pytest.approx(th.cell_start_c + 3 * th.cell_rise_c_per_h)
    assert world.arm_temperature_c() - t0 > 0.9 * th.warmup_rise_c
    # A move reports joints from the encoders and notes the direction each joint came from.
    world.move_robot("r1", q)
    world.move_robot("r1", q - 0.01)
    assert np.all(r.approach == -1.0)


def test_ideal_world_has_none_of_the_terms():
    ideal = World.from_file(CONFIG / "sim" / "world_ideal.toml")
    r = ideal.robot("r1")
    assert not np.any(r.truth.transmission_rad)
    assert not np.any(r.truth.backlash_rad)
    assert r.truth.expansion_per_c == 0.0
    assert np.all(np.isinf(r.truth.beam_ei_n_mm2))


def test_repeatability_matches_the_datasheet(world):
    p = programs()[0]
    pos = []
    for _ in range(200):
        world.move_robot(p["robot"], np.radians(p["joints_deg"]))
        pos.append(world.H_w_s(p["robot"])[:3, 3])
    spread = np.linalg.norm(np.array(pos) - np.mean(pos, axis=0), axis=1)
    # UP50N ±0.07 mm: 3σ of the 3D scatter at the sensor in the band 0.04 .. 0.10 mm
    assert 0.04 < 3 * np.sqrt(np.mean(spread**2)) < 0.10


def test_same_seed_same_world_and_noise():
    a, b = World.from_file(WORLD), World.from_file(WORLD)
    for w in (a, b):
        w.load_body("VIN-A")
        w.place_smr("fiducial", "1")
    np.testing.assert_array_equal(a.tracker_measure()[0], b.tracker_measure()[0])
    np.testing.assert_array_equal(a.body.centres_w_mm[7], b.body.centres_w_mm[7])
    np.testing.assert_array_equal(
        a.probe(("key", "rod", "face"), 5)[0], b.probe(("key", "rod", "face"), 5)[0]
    )
    other = load_world_config(WORLD).model_copy(update={"seed": 7})
    c = World(other, WORLD.parent)
    c.place_smr("fiducial", "1")
    assert not np.array_equal(a.tracker_measure()[0], c.tracker_measure()[0])


def test_a_body_keeps_its_deviations_and_moves_with_relocation(world):
    first = world.load_body("VIN-B").centres_w_mm[7]
    second = world.load_body("VIN-B")
    body_frame = invert(second.H_w_body)
    # in the body's own frame the feature is where it was, up to the first relocation
    moved = np.linalg.norm(transform_points(body_frame, second.centres_w_mm[7]) - first)
    assert moved < 0.5
    assert not np.array_equal(first, second.centres_w_mm[7])


def test_arm_probes_lie_on_the_probed_shapes(world):
    world.put_sensor_on_bench("r1")
    P, r_probe = world.probe(("plate_sphere", "1"), 40)
    fit = fit_sphere(P)
    assert fit.radius_mm == pytest.approx(
        world.artefacts.sphere_plate.radius_mm + r_probe, abs=0.03
    )
    true_c = transform_points(
        compose(invert(world.H_w_a("r1")), world.H_w_p()),
        np.array(world.artefacts.sphere_plate.centers_p_mm[1]),
    )
    # the calibration fits with the known radius; on a 70° cap that is what pins the centre
    known = fit_sphere(P, radius_mm=world.artefacts.sphere_plate.radius_mm + r_probe)
    assert np.linalg.norm(known.center - true_c) < 0.02
    pin_a, _ = world.probe(("key", "sensor", "pin"), 30)
    H_k_a = compose(invert(world.key_frame_w("sensor", "r1")), world.H_w_a("r1"))
    pin_k = transform_points(H_k_a, pin_a)
    rho = np.hypot(pin_k[:, 0], pin_k[:, 1])  # distance from the pin-hole axis (z of K)
    np.testing.assert_allclose(rho, world.config.key.pin_hole_radius_mm - r_probe, atol=0.06)
    assert np.all((pin_k[:, 2] < 0) & (pin_k[:, 2] > -world.config.key.pin_hole_depth_mm))


def test_rendered_hole_edge_matches_projection_of_the_true_hole(world):
    world.load_body("VIN-C")
    p = next(p for p in programs() if p["feature"] == "F007")
    world.move_robot(p["robot"], np.radians(p["joints_deg"]))
    f = world.feature_in_view(p["robot"])
    assert f is not None
    assert f.name == "F007"
    sensor = world.robot(p["robot"]).sensor
    H_s_w = invert(world.H_w_s(p["robot"]))
    c_s = transform_points(H_s_w, world.body.centres_w_mm[7])
    n_s = transform_vectors(H_s_w, world.body.normals_w[7])
    u, v = plane_basis(n_s)
    t = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    radius = world.body.diameters_mm[7] / 2
    image = world.render(p["robot"]).astype(float)

    def project(P):
        uv, _ = cv2.projectPoints(
            P, np.zeros(3), np.zeros(3), sensor.camera_matrix, sensor.dist_coeffs
        )
        return uv.reshape(-1, 2)

    def sample(uv):
        return image[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)]

    ring = lambda r: c_s + r * (np.outer(np.cos(t), u) + np.outer(np.sin(t), v))  # noqa: E731
    # 0.5 mm (≈ 7 px) inside the rim is the dark cavity, 0.5 mm outside is lit sheet metal
    inside, outside = sample(project(ring(radius - 0.5))), sample(project(ring(radius + 0.5)))
    assert np.median(outside) > 2 * np.median(inside) + 20


def test_programs_file_is_what_the_generator_makes():
    rows = make_programs(load_cell_layout(WORLD), WORLD.parent)
    stored = programs()
    assert [r["feature"] for r in rows] == [s["feature"] for s in stored]
    for r, s in zip(rows, stored, strict=True):
        np.testing.assert_allclose(r["joints_deg"], s["joints_deg"], atol=1e-5)


def test_unreachable_feature_is_named():
    world = load_cell_layout(WORLD)
    far = Feature(
        id=99,
        name="F099",
        kind="surface",
        nominal_mm=(9000.0, 0.0, 500.0),
        normal=(0.0, 0.0, 1.0),
        tolerance_mm=1,
        normal_tolerance_mm=1,
        robot="r1",
        posture=1,
    )
    with pytest.raises(PostureError, match=r"feature F099 .* of robot r1"):
        program_for(world.robots[0], [far], WORLD.parent)


def test_world_config_errors_name_the_path(tmp_path):
    text = WORLD.read_text().replace("sigma_mm = 0.0125", 'sigma_mm = "tiny"')
    bad = tmp_path / "world.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=r'arm\.sigma_mm: expected a number, got "tiny"'):
        load_world_config(bad)


def test_operations_refused_in_the_wrong_state(world):
    world.mount("r3", "target")
    with pytest.raises(WorldError, match="sensor is not mounted"):
        world.H_w_s("r3")
    with pytest.raises(WorldError, match="no robot 'r9'"):
        world.robot("r9")


def test_station_sim_check_validates_the_world_and_its_programs(tmp_path, capsys):
    import shutil

    from sim_devices.station_sim import main as station_sim

    config = Path(__file__).resolve().parents[2] / "config"
    assert station_sim(["--config", str(config / "sim" / "world.toml"), "--check"]) == 0
    assert capsys.readouterr().out.strip() == "OK"
    shutil.copytree(config, tmp_path / "config")
    world = tmp_path / "config" / "sim" / "world.toml"
    world.write_text(world.read_text().replace("seed = 2009", 'seed = "2009"'))
    programs = tmp_path / "config" / "sim" / "programs.toml"
    assert station_sim(["--config", str(world), "--check"]) == 1
    assert f'{world}: seed: expected an integer, got "2009"' in capsys.readouterr().out
    world.write_text(world.read_text().replace('seed = "2009"', "seed = 2009"))
    programs.write_text(programs.read_text().replace("joints_deg", "joints", 1))
    assert station_sim(["--config", str(world), "--check"]) == 1
    assert f"{programs}: postures[0].joints_deg: missing" in capsys.readouterr().out


def test_instrument_systematics_stay_inside_their_specs(world):
    """Tracker systematics inside the MPE at every fiducial; arm inside ±0.034 mm in reach."""
    tc = world.config.tracker
    for p_w in world.artefacts.fixture.fiducials_w_mm:
        p_t = transform_points(invert(world.H_w_t), np.array(p_w))
        err = np.linalg.norm(world.tracker_systematic(p_t) - p_t)
        mpe = tc.mpe_constant_mm + tc.mpe_per_metre_mm * np.linalg.norm(p_t) / 1000.0
        assert 0.0 < err < mpe
    P = np.random.default_rng(3).uniform(-900.0, 900.0, (500, 3))
    dev = np.linalg.norm(world._arm_sys(P) - P, axis=1)
    assert 0.0 < dev.max() < 0.034


def test_artefacts_differ_from_their_certificates_within_the_uncertainty(world):
    pairs = [
        (
            world.certificate.sphere_plate.centers_p_mm,
            world.artefacts.sphere_plate.centers_p_mm,
            world.certificate.sphere_plate.uncertainty_mm,
        ),
        (
            world.certificate.target.nests_g_mm,
            world.artefacts.target.nests_g_mm,
            world.certificate.target.uncertainty_mm,
        ),
        (
            world.certificate.fixture.fiducials_w_mm,
            world.artefacts.fixture.fiducials_w_mm,
            world.certificate.fixture.uncertainty_mm,
        ),
    ]
    for cert, true, u in pairs:
        d = np.abs(np.array(true) - np.array(cert))
        # N(0, (U/2)²) per coordinate: nonzero, and inside 2U (4σ) for these few draws.
        assert 0.0 < d.max() < 2 * u


def test_the_second_world_is_what_draw_world_makes():
    """world_b.toml = bench/draw_world.py --seed 4711 of world.toml: other seed, other values,
    the same magnitudes and comments."""
    import sys

    sys.path.insert(0, str(CONFIG.parent / "bench"))
    import draw_world

    base = WORLD.read_text()
    b = (CONFIG / "sim" / "world_b.toml").read_text()
    assert b.split("\n", 1)[1] == draw_world.redraw(base, 4711)
    a, wb = load_world_config(WORLD), load_world_config(CONFIG / "sim" / "world_b.toml")
    assert wb.seed == 4711 != a.seed
    for ra, rb in zip(a.robots, wb.robots, strict=True):
        assert ra.link_errors != rb.link_errors
        assert ra.H_k_s_error != rb.H_k_s_error
        assert ra.stiffness_knm_per_rad == rb.stiffness_knm_per_rad
        for m_cat, m in zip(draw_world.CATALOGUE_MASSES_KG, rb.link_masses_kg, strict=True):
            assert m_cat == 0.0 or 0.099 < abs(m / m_cat - 1.0) < 0.251
    assert wb.thermal == a.thermal
    assert wb.backlash == a.backlash


def test_each_sensor_is_its_own_unit_within_tolerance(world):
    nominal = load_sensor_model(CONFIG / "sensors" / "line_cross_v1.toml")
    fx = []
    for name, r in world.robots.items():
        c, n = r.sensor.camera, nominal.camera
        assert r.config.sensor_truth is not None, name
        assert abs(c.fx_px / n.fx_px - 1) <= 0.005
        assert abs(c.fy_px / n.fy_px - 1) <= 0.0051
        assert abs(c.cx_px - n.cx_px) <= 5
        assert abs(c.cy_px - n.cy_px) <= 5
        for true, nom in zip(r.sensor.lasers, nominal.lasers, strict=True):
            tilt = np.degrees(np.arccos(np.clip(np.dot(true.normal, nom.normal), -1, 1)))
            assert 0 < tilt <= 0.1 + 1e-6, (name, true.name)
        fx.append(c.fx_px)
    assert len(set(fx)) == len(fx)  # every unit differs
    ideal = World.from_file(CONFIG / "sim" / "world_ideal.toml")
    assert all(r.sensor == nominal for r in ideal.robots.values())


def test_the_sensor_units_switch_makes_every_sensor_its_nominal_file(tmp_path):
    """`[sensor_units] enabled = false` (what Stack(sensor_units=False) writes into its copy)."""
    nominal = load_sensor_model(CONFIG / "sensors" / "line_cross_v1.toml")
    cfg = load_world_config(WORLD)
    off = cfg.model_copy(
        update={"sensor_units": cfg.sensor_units.model_copy(update={"enabled": False})}
    )
    assert all(r.sensor == nominal for r in World(off, WORLD.parent).robots.values())
    copy = tmp_path / "world.toml"
    copy.write_text(WORLD.read_text())
    switch_off_sensor_units(copy)
    assert not load_world_config(copy).sensor_units.enabled
    with pytest.raises(ValueError, match="no `\\[sensor_units\\] enabled = true`"):
        switch_off_sensor_units(copy)  # already off: nothing to switch


def _sensor_over_board(world: World, name: str) -> None:
    """Move robot `name` (nominal model, IK) so that its sensor looks at its bench board."""
    rc = world.robot(name).config
    model = load_robot_model(WORLD.parent / rc.model_file)
    H_f_s = compose(rc.H_f_k_design.H, rc.H_k_s_design.H)
    H_b_s = translation((48.0, 40.0, -200.0))  # 200 mm above the board centre, facing it
    H_b_f = compose(invert(rc.H_w_b_design.H), rc.H_w_board_design.H, H_b_s, invert(H_f_s))
    q0 = model.joints_from_controller(np.radians(rc.calibration_joints_deg))
    world.mount(name, "sensor")
    world.move_robot(name, model.joints_to_controller(ik(model, H_b_f, q0, tool=np.eye(4)).q_rad))


def test_the_bench_board_is_rendered_with_the_lights_asked_for(world):
    _sensor_over_board(world, "r1")
    assert world.board_in_view("r1") is not None
    board = load_board(CONFIG / "boards.toml")
    ring = world.render("r1", 600.0, lights=SimLights(laser=False, ring=True))
    assert len(detect_board(ring, board, "v").ids) >= 40
    stripes = world.render("r1", 300.0, lights=SimLights(laser=True, ring=False))
    dark = np.percentile(stripes, 50)
    assert dark < 20
    assert stripes.max() > dark + 80
    assert world.board_in_view("r2") is None  # r2 looks elsewhere

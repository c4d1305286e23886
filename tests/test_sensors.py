import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from acms_fmu import ACMSModel, Plant
from acms_fmu.model.kernels.outputs import OUT_BODY_RATE, OUT_QUATERNION, OUT_SPECIFIC_FORCE, plant_outputs
from acms_fmu.model.params import ParameterError
from acms_fmu.bridge.geomagnetic import earth_field
from acms_fmu.bridge.sensors import NO_NOISE, RateGate, SensorNoise, SensorParams, SensorSuite, isa, pressure_altitude


def outputs(plant):
    o = plant_outputs(plant.state, plant.actuation.input_vector(thrusts=[0] * 8), plant.model.constants)
    return {
        "quaternion": o[OUT_QUATERNION : OUT_QUATERNION + 4],
        "body_rate": o[OUT_BODY_RATE : OUT_BODY_RATE + 3],
        "specific_force": o[OUT_SPECIFIC_FORCE : OUT_SPECIFIC_FORCE + 3],
    }


def test_level_vehicle_at_rest_reads_minus_g_on_z():
    """Held still (hover thrust balancing gravity): the accelerometer reads -g along FRD z."""
    model = ACMSModel()
    plant = Plant(model)
    inp = plant.actuation.input_vector(force=[0, 0, model.total_mass * model.gravity])
    o = plant_outputs(plant.state, inp, model.constants)
    acc = SensorSuite().accelerometer(o[OUT_SPECIFIC_FORCE : OUT_SPECIFIC_FORCE + 3])
    np.testing.assert_allclose(acc, [0, 0, -9.80665], atol=1e-12)
    assert np.allclose(SensorSuite().gyroscope(o[OUT_BODY_RATE : OUT_BODY_RATE + 3]), 0)


def test_free_fall_reads_zero():
    plant = Plant()
    np.testing.assert_allclose(SensorSuite().accelerometer(outputs(plant)["specific_force"]), 0, atol=1e-12)


@pytest.mark.parametrize("yaw_enu, heading", [(math.pi / 2, 0.0), (0.0, 90.0), (-math.pi / 2, 180.0)])
def test_magnetometer_follows_heading(yaw_enu, heading):
    """Facing north (ENU yaw 90 deg) the body x axis reads the field's north component."""
    q = Rotation.from_euler("ZYX", [yaw_enu, 0, 0]).as_quat()[[3, 0, 1, 2]]
    suite = SensorSuite()
    m = suite.magnetometer(q)
    field = suite.mag_field_ned
    h = math.radians(heading)
    R_ned_frd = Rotation.from_euler("ZYX", [h, 0, 0]).as_matrix()  # independent: FRD heading in NED
    np.testing.assert_allclose(m, R_ned_frd.T @ field, atol=1e-12)
    assert m[2] == pytest.approx(field[2])  # level: vertical component unchanged


def test_isa_standard_values():
    p, t = isa(0.0)
    assert p == pytest.approx(1013.25) and t == pytest.approx(15.0)
    p, t = isa(11000.0)
    assert p == pytest.approx(226.32, rel=1e-3) and t == pytest.approx(-56.5)
    for h in (-100.0, 0.0, 488.0, 3000.0):
        assert pressure_altitude(isa(h)[0]) == pytest.approx(h, abs=1e-6)


def test_barometer_and_gps_are_consistent_with_home():
    s = SensorSuite()
    p, alt, temp = s.barometer([0, 0, 0])
    assert alt == pytest.approx(488.0) and p == pytest.approx(isa(488.0)[0])
    fix = s.gps([100.0, 200.0, 5.0], [1.0, 2.0, -0.5])
    assert fix["alt_m"] == pytest.approx(493.0)
    assert fix["lat_deg"] > SensorParams().home_lat_deg and fix["lon_deg"] > SensorParams().home_lon_deg
    np.testing.assert_allclose(fix["vel_ned"], [2.0, 1.0, 0.5])
    assert fix["course_deg"] == pytest.approx(math.degrees(math.atan2(1.0, 2.0)))


def test_noise_is_seeded_and_has_the_configured_size():
    p = SensorParams(noise=SensorNoise(), gyro_bias=(0.01, 0.0, 0.0), seed=7)
    a, b = SensorSuite(p), SensorSuite(p)
    ra = np.array([a.accelerometer([0, 0, 9.8]) for _ in range(4000)])
    rb = np.array([b.accelerometer([0, 0, 9.8]) for _ in range(4000)])
    np.testing.assert_array_equal(ra, rb)
    # Gazebo-classic's 0.00637 m/s^2/sqrt(Hz) sampled at 250 Hz: 0.1007 m/s^2 per sample
    assert ra.std(axis=0) == pytest.approx([0.00637 * math.sqrt(250.0)] * 3, rel=0.05)
    gyro = np.array([a.gyroscope([0, 0, 0]) for _ in range(4000)])
    assert gyro.mean(axis=0) == pytest.approx([0.01, 0, 0], abs=0.002)
    assert SensorSuite(SensorParams(gyro_bias=(0.01, 0.0, 0.0))).gyroscope([0, 0, 0])[0] == 0.01  # no noise
    c = SensorSuite(SensorParams(noise=SensorNoise(), seed=8))
    assert not np.array_equal(c.accelerometer([0, 0, 9.8]), SensorSuite(p).accelerometer([0, 0, 9.8]))


def test_noise_scale_and_validation():
    half = SensorNoise().scaled(0.5)
    assert half.accel_density == pytest.approx(0.00637 / 2) and half.gps_velocity_ms[2] == pytest.approx(0.079)
    assert SensorNoise().scaled(0.0) == NO_NOISE and NO_NOISE.is_off and not SensorNoise().is_off
    assert SensorParams().noise.is_off  # plain sensor models are exact; the PX4 bridge turns noise on
    with pytest.raises(ParameterError, match="noise scale"):
        SensorNoise().scaled(-1.0)
    with pytest.raises(ParameterError, match="sensors.noise.baro_hpa"):
        SensorNoise(baro_hpa=float("nan"))


@pytest.mark.parametrize("lat, lon", [(47.397742, 8.545594), (-33.8688, 151.2093), (64.1466, -21.9426)])
def test_magnetometer_reads_the_world_magnetic_model_at_home(lat, lon):
    """The NED field from declination, inclination and strength equals the model's own
    north, east and down components; down is positive north of the magnetic equator."""
    from wmm import wmm_calc

    suite = SensorSuite(SensorParams(home_lat_deg=lat, home_lon_deg=lon, home_alt_m=100.0, magnetic_model_year=2026.5))
    model = wmm_calc()
    model.setup_env(lat, lon, 100.0, unit="m", msl=True)
    model.setup_time(dyear=2026.5)
    xyz = np.array([model.get_Bx()[0], model.get_By()[0], model.get_Bz()[0]]) * 1e-5  # nT -> gauss
    np.testing.assert_allclose(suite.mag_field_ned, xyz, atol=1e-9)
    assert np.sign(suite.mag_field_ned[2]) == np.sign(lat)
    level_north = Rotation.from_euler("ZYX", [math.pi / 2, 0, 0]).as_quat()[[3, 0, 1, 2]]
    np.testing.assert_allclose(suite.magnetometer(level_north), xyz, atol=1e-9)  # FRD facing north = NED


def test_earth_field_at_px4s_default_home():
    """Zurich: inclination about +63.5 deg, declination about +3.7 deg east, 0.48 gauss."""
    f = earth_field(47.397742, 8.545594, 488.0, 2026.0)
    assert f.inclination_deg == pytest.approx(63.5, abs=0.3)
    assert f.declination_deg == pytest.approx(3.6, abs=0.4)
    assert f.strength_gauss == pytest.approx(0.484, abs=0.005)
    n, e, d = f.ned_gauss
    assert math.degrees(math.atan2(e, n)) == pytest.approx(f.declination_deg)
    assert math.hypot(n, e, d) == pytest.approx(f.strength_gauss)


def test_gps_course_unknown_when_stationary():
    noisy = SensorSuite(SensorParams(noise=SensorNoise()))
    assert not noisy.gps([0, 0, 0], [0, 0, 0])["course_known"]  # velocity noise alone is no course
    moving = noisy.gps([0, 0, 0], [0.0, 2.0, 0.0])  # 2 m/s north
    assert moving["course_known"] and min(moving["course_deg"], 360 - moving["course_deg"]) < 10
    exact = SensorSuite()
    assert not exact.gps([0, 0, 0], [1e-9, 0, 0])["course_known"]  # below HIL_GPS's 1 cm/s
    assert exact.gps([0, 0, 0], [0.05, 0, 0])["course_known"]
    assert noisy.gps([0, 0, 0], [0, 0, 0])["eph_m"] == 0.2 and exact.gps([0, 0, 0], [0, 0, 0])["epv_m"] == 0.01


def test_rate_gate():
    g = RateGate(250.0)
    due = [t for t in range(0, 20001, 1000) if g.due(t)]
    assert due == [0, 4000, 8000, 12000, 16000, 20000]
    with pytest.raises(ParameterError, match="sensors.gps_rate_hz"):
        SensorParams(gps_rate_hz=0.0)

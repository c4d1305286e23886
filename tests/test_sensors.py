import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from acms_fmu import ACMSModel, Plant
from acms_fmu._kernels import plant_outputs
from acms_fmu.params import ParameterError
from acms_fmu.sensors import RateGate, SensorParams, SensorSuite, isa, pressure_altitude


def outputs(plant):
    o = plant_outputs(plant.state, plant.actuation.input_vector(thrusts=[0] * 8), *plant.model.data)
    return {"quaternion": o[13:17], "body_rate": o[10:13], "specific_force": o[23:26]}


def test_level_vehicle_at_rest_reads_minus_g_on_z():
    """Held still (hover thrust balancing gravity): the accelerometer reads -g along FRD z."""
    model = ACMSModel()
    plant = Plant(model)
    inp = plant.actuation.input_vector(force=[0, 0, model.total_mass * model.gravity])
    o = plant_outputs(plant.state, inp, *model.data)
    acc = SensorSuite().accelerometer(o[23:26])
    np.testing.assert_allclose(acc, [0, 0, -9.80665], atol=1e-12)
    assert np.allclose(SensorSuite().gyroscope(o[10:13]), 0)


def test_free_fall_reads_zero():
    plant = Plant()
    np.testing.assert_allclose(SensorSuite().accelerometer(outputs(plant)["specific_force"]), 0, atol=1e-12)


@pytest.mark.parametrize("yaw_enu, heading", [(math.pi / 2, 0.0), (0.0, 90.0), (-math.pi / 2, 180.0)])
def test_magnetometer_follows_heading(yaw_enu, heading):
    """Facing north (ENU yaw 90 deg) the body x axis reads the field's north component."""
    q = Rotation.from_euler("ZYX", [yaw_enu, 0, 0]).as_quat()[[3, 0, 1, 2]]
    m = SensorSuite().magnetometer(q)
    field = np.array(SensorParams().mag_field_ned_gauss)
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
    p = SensorParams(accel_noise=0.05, gyro_bias=(0.01, 0.0, 0.0), seed=7)
    a, b = SensorSuite(p), SensorSuite(p)
    ra = np.array([a.accelerometer([0, 0, 9.8]) for _ in range(4000)])
    rb = np.array([b.accelerometer([0, 0, 9.8]) for _ in range(4000)])
    np.testing.assert_array_equal(ra, rb)
    assert ra.std(axis=0) == pytest.approx([0.05] * 3, rel=0.05)
    assert SensorSuite(p).gyroscope([0, 0, 0])[0] == 0.01


def test_rate_gate():
    g = RateGate(250.0)
    due = [t for t in range(0, 20001, 1000) if g.due(t)]
    assert due == [0, 4000, 8000, 12000, 16000, 20000]
    with pytest.raises(ParameterError, match="sensors.gps_rate_hz"):
        SensorParams(gps_rate_hz=0.0)

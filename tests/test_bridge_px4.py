"""The PX4 simulator API against a PX4 stand-in rebuilt from PX4's source
(tests/px4_standin.py cites the PX4 file of each rule): it connects and requests the
ground-truth interval as SimulatorMavlink does, flies with the outputs PX4 computes from
the generated airframe, applies DataValidator's stale rule to every sensor axis, checks the
magnetic field against the geomagnetic model, drops and duplicates actuator messages.
Everything on 127.0.0.1, every wait bounded."""

import csv
import logging
import math
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from acms_fmu.bridge.frames import quat_ned_frd_to_enu_flu
from acms_fmu.bridge.geomagnetic import earth_field
from acms_fmu.bridge.sensors import SensorNoise, SensorParams, isa, quat_to_matrix
from acms_fmu.bridge.airframe import px4_airframe
from acms_fmu.bridge.px4 import COG_UNKNOWN, PX4Bridge
from px4_standin import (
    ACCEL_FIFO_SCALE,
    GYRO_FIFO_SCALE,
    MAG_EQUAL_COUNT,
    N_SIM_OUTPUTS,
    DataValidator,
    PX4StandIn,
    fifo,
    parse_airframe,
    px4_wmm,
)

AIRFRAME = parse_airframe(px4_airframe())
HOVER = AIRFRAME["MPC_THR_HOVER"]
STEP_US = 4000
G = 9.80665
ACC_FIELDS, GYRO_FIELDS, MAG_FIELDS, BARO_FIELDS = 0x7, 0x38, 0x1C0, (1 << 9) | (1 << 11) | (1 << 12)
NOISE = SensorNoise()  # the bridge's default
HOMES = {"Zurich (PX4's default)": (47.397742, 8.545594, 488.0), "Sydney": (-33.8688, 151.2093, 58.0)}


class Running:
    """A bridge serving on an ephemeral 127.0.0.1 port in a thread."""

    def __init__(self, fmus, **kwargs):
        kwargs.setdefault("lockstep_timeout_s", 1.0)  # long unless a test is about the timeout
        self.bridge = PX4Bridge(fmus / "ACMSPlant.fmu", port=0, **kwargs)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.bridge.serve, args=(self.stop,), daemon=True)
        self.thread.start()
        assert self.bridge.bound.wait(10)

    def px4(self) -> PX4StandIn:
        return PX4StandIn(self.bridge.port, AIRFRAME)

    def close(self):
        self.stop.set()
        self.thread.join(5)
        self.bridge.close()


@pytest.fixture()
def running(fmus):
    r = Running(fmus)
    yield r
    r.close()


def axes(msgs, bits, *names):
    return np.array([[getattr(m, n) for n in names] for m in msgs if m.fields_updated & bits == bits])


def test_connects_as_simulator_mavlink_and_locksteps(running):
    b = running.bridge
    px4 = running.px4()
    first = px4.next()
    assert first.time_usec > 0  # PX4 sends no actuators stamped 0 (SimulatorMavlink::send_controls)
    assert first.fields_updated == 0x1FFF & ~(1 << 10)  # every sensor but airspeed at the first step
    px4.start_lockstep()
    sensors = px4.fly(100)
    assert np.all(np.diff([m.time_usec for m in sensors]) == STEP_US)
    states = [px4.next("HIL_STATE_QUATERNION", timeout=0.5) for _ in range(60)]
    assert all(states)  # PX4's 5000 us request honoured (200 Hz: 80 in 100 steps)
    steps = b.stats.steps
    time.sleep(0.3)  # PX4 is late but within the lockstep timeout: the simulation waits
    assert b.stats.steps == steps and b.stats.held_steps == 0
    assert px4.fly(1)[0].time_usec == sensors[-1].time_usec + STEP_US
    px4.close()


def test_a_lost_actuator_message_is_a_held_step_and_the_loop_goes_on(fmus):
    r = Running(fmus, lockstep_timeout_s=0.2)
    try:
        px4 = r.px4()
        px4.start_lockstep()
        before = px4.fly(20, HOVER)[-1]
        sent = time.monotonic()  # PX4's answer to `before` is lost
        held = px4.next(timeout=3.0)
        waited = time.monotonic() - sent
        assert held.time_usec == before.time_usec + STEP_US and 0.15 < waited < 1.5
        assert r.bridge.stats.held_steps == 1
        assert np.allclose(r.bridge.thrusts, r.bridge.thrusts[0]) and r.bridge.thrusts[0] > 0  # inputs held
        after = px4.fly(50, HOVER)
        assert np.all(np.diff([held.time_usec] + [m.time_usec for m in after]) == STEP_US)
        assert r.bridge.stats.held_steps == 1  # back in lockstep
        px4.close()
    finally:
        r.close()


def test_a_duplicate_actuator_message_does_not_advance_the_clock(running):
    b = running.bridge
    px4 = running.px4()
    px4.start_lockstep()
    px4.fly(10)
    msg = px4.actuators([0.0] * N_SIM_OUTPUTS, armed=False)
    px4.send(msg)
    answered = px4.next()
    steps, stale = b.stats.steps, b.stats.stale_actuator_messages
    px4.send(msg)  # the same message again, for the step already taken
    assert px4.next(timeout=0.4) is None and b.stats.steps == steps
    assert b.stats.stale_actuator_messages == stale + 1
    px4.sock.sendall(px4.actuators([0.0] * N_SIM_OUTPUTS, armed=False).pack(px4.mav) * 2)  # twice in one packet
    assert px4.next().time_usec == answered.time_usec + STEP_US
    assert px4.next(timeout=0.4) is None and b.stats.steps == steps + 1
    assert b.stats.stale_actuator_messages == stale + 2 and b.stats.held_steps == 0
    px4.close()


def test_vehicle_at_rest_reads_gravity_baro_gps_and_ground_truth(running):
    px4 = running.px4()
    px4.start_lockstep()
    sensors = px4.fly(250, armed=False)  # one second on the ground
    acc = axes(sensors[-100:], ACC_FIELDS, "xacc", "yacc", "zacc")
    np.testing.assert_allclose(acc.mean(axis=0), [0, 0, -G], atol=0.04)  # 0.1 m/s^2 noise, 100 samples
    assert acc.std(axis=0) == pytest.approx([NOISE.accel_density * math.sqrt(250)] * 3, rel=0.3)
    baro = axes(sensors, BARO_FIELDS, "abs_pressure", "pressure_alt")
    assert 40 <= len(baro) <= 60  # 50 Hz
    home = SensorParams()
    gear = running.bridge.params.uav.gear_height
    assert baro[:, 1].mean() == pytest.approx(home.home_alt_m + gear, abs=0.05)
    assert baro[:, 0].mean() == pytest.approx(isa(home.home_alt_m + gear)[0], abs=0.005)
    gps = px4.next("HIL_GPS")
    assert gps.fix_type == 3 and gps.cog == COG_UNKNOWN  # stationary: course unknown
    assert (gps.eph, gps.epv) == (round(NOISE.gps_horizontal_m * 100), round(NOISE.gps_vertical_m * 100))
    assert gps.lat == pytest.approx(home.home_lat_deg * 1e7, abs=100) and gps.lon == pytest.approx(
        home.home_lon_deg * 1e7, abs=150
    )
    state = px4.latest("HIL_STATE_QUATERNION")
    assert state.attitude_quaternion[0] == pytest.approx(math.sqrt(0.5), abs=1e-6)  # ENU yaw 0 = facing east
    assert max(abs(state.xacc), abs(state.yacc), abs(state.zacc)) <= 20  # at rest: none (mm/s^2)
    px4.close()


def test_gps_time_is_utc_and_sensor_time_simulated(running):
    """HIL_GPS.time_usec is UTC (PX4 copies it into the GPS report's time_utc_usec,
    SimulatorMavlink::handle_message_hil_gps); HIL_SENSOR's stays the simulated clock."""
    before = time.time()
    px4 = running.px4()
    px4.start_lockstep()
    sensors = px4.fly(50, armed=False)
    gps = px4.latest("HIL_GPS")
    px4.close()
    assert sensors[-1].time_usec < 1e6  # 50 steps of 4 ms after the free-run: simulated time
    assert before - 60 < gps.time_usec * 1e-6 < time.time() + 60  # an epoch time of today, not of 1970
    # UTC advances with the simulated clock from the run's wall-clock start: the GPS fix is
    # sent with the HIL_SENSOR of its step
    assert gps.time_usec - running.bridge.utc_start_us in {m.time_usec for m in sensors}


def test_record_writes_the_plants_truth_per_step(fmus, tmp_path):
    """--record: one CSV row per step with the clock, the pose, the tip and the inputs."""
    from acms_fmu.bridge.record import columns

    path = tmp_path / "truth.csv"
    r = Running(fmus, record=path)
    try:
        px4 = r.px4()
        px4.start_lockstep()
        px4.fly(100, HOVER)
        # the step that answered the last actuator message (the bridge now waits for the next)
        steps, position, tip, thrust = (
            r.bridge.stats.steps,
            r.bridge.plant.position.copy(),
            r.bridge.plant.tip.copy(),
            r.bridge.thrusts[0],
        )
        px4.close()
    finally:
        r.close()
    rows = list(csv.reader(path.open()))
    assert rows[0] == columns(8)
    data = np.array(rows[1:], dtype=float)
    assert len(data) >= steps > 100
    np.testing.assert_allclose(np.diff(data[:, 0]), STEP_US * 1e-6, atol=1e-9)
    row = dict(zip(rows[0], data[steps - 1]))
    np.testing.assert_allclose([row["position_x"], row["position_y"], row["position_z"]], position, atol=1e-5)
    np.testing.assert_allclose([row["tip_x"], row["tip_y"], row["tip_z"]], tip, atol=1e-5)
    assert row["tip_z"] < row["position_z"] and row["thrust_1"] == pytest.approx(thrust, abs=1e-4)
    assert row["refused"] == 0


def test_ground_truth_acceleration_is_ned_in_mm_per_s2(fmus):
    """PX4 divides HIL_STATE_QUATERNION's xacc..zacc by 1000 into the local position's NED
    acceleration: in free fall that is +g down, while the accelerometer reads 0."""
    r = Running(fmus, ground=False)
    try:
        px4 = r.px4()
        px4.start_lockstep()
        px4.fly(10, armed=False)
        state = px4.latest("HIL_STATE_QUATERNION")
        assert (state.xacc, state.yacc) == (0, 0) and state.zacc == pytest.approx(G * 1000, abs=2)
        px4.close()
    finally:
        r.close()


@pytest.mark.parametrize("ground", [True, False], ids=["at rest", "in hover"])
def test_every_sensor_axis_passes_px4s_stale_rule(fmus, ground):
    """DataValidator at rest on the ground and in hover (PX4's hover command from the
    airframe), on the values PX4 holds (the IMU through its int16 FIFO): never more than 100
    equal consecutive values (1000 for the magnetometer) with the default noise, while
    noiseless sensors fail it."""

    def validators(bridge_kwargs, cycles):
        r = Running(fmus, ground=ground, **bridge_kwargs)
        try:
            px4 = r.px4()
            px4.start_lockstep()
            sensors = px4.fly(cycles, HOVER if not ground else 0.0, armed=not ground)
            px4.close()
        finally:
            r.close()
        checks = {
            "accel": (ACC_FIELDS, ("xacc", "yacc", "zacc"), ACCEL_FIFO_SCALE, DataValidator()),
            "gyro": (GYRO_FIELDS, ("xgyro", "ygyro", "zgyro"), GYRO_FIFO_SCALE, DataValidator()),
            "mag": (MAG_FIELDS, ("xmag", "ymag", "zmag"), None, DataValidator(MAG_EQUAL_COUNT)),
            "baro": (BARO_FIELDS, ("abs_pressure",), None, DataValidator()),
        }
        for bits, names, scale, v in checks.values():
            for row in axes(sensors, bits, *names):
                v.put(row if scale is None else fifo(row, scale))
        return {k: c[3] for k, c in checks.items()}

    noisy = validators({}, 900)  # 3.6 s: 360 magnetometer samples
    assert not any(v.stale for v in noisy.values()), {k: v.max_count for k, v in noisy.items()}
    exact = validators({"sensors": SensorParams()}, 900)
    assert exact["accel"].stale and exact["gyro"].stale and exact["mag"].stale  # the rule can fail


@pytest.mark.parametrize("home", list(HOMES), ids=list(HOMES))
def test_magnetometer_reads_the_geomagnetic_model_at_home(fmus, home):
    """Field back in NED from the magnetometer and the ground-truth attitude: equal to the
    World Magnetic Model's at the home, and to PX4's own tables (what EKF2 compares with)
    well inside EKF2's checks (EKF2_MAG_CHK_STR 0.2 gauss, EKF2_MAG_CHK_INC 20 deg)."""
    lat, lon, alt = HOMES[home]
    r = Running(fmus, sensors=SensorParams(home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt, noise=NOISE))
    try:
        px4 = r.px4()
        px4.start_lockstep()
        sensors = px4.fly(250, armed=False)
        q = px4.latest("HIL_STATE_QUATERNION").attitude_quaternion
        px4.close()
    finally:
        r.close()
    R_ned_frd = quat_to_matrix(q)  # the same attitude in ENU/FLU is quat_ned_frd_to_enu_flu(q)
    assert np.allclose(quat_to_matrix(quat_ned_frd_to_enu_flu(q))[2], [0, 0, 1], atol=1e-3)  # level
    mag = axes(sensors, MAG_FIELDS, "xmag", "ymag", "zmag")
    n, e, d = R_ned_frd @ mag.mean(axis=0)
    declination, inclination = math.degrees(math.atan2(e, n)), math.degrees(math.atan2(d, math.hypot(n, e)))
    strength = math.sqrt(n * n + e * e + d * d)
    model = earth_field(lat, lon, alt)
    assert declination == pytest.approx(model.declination_deg, abs=0.3)
    assert inclination == pytest.approx(model.inclination_deg, abs=0.3)
    assert strength == pytest.approx(model.strength_gauss, abs=0.002)
    px4_decl, px4_incl, px4_strength = px4_wmm(lat, lon)
    assert declination == pytest.approx(px4_decl, abs=1.5)  # heading error PX4 would see
    assert inclination == pytest.approx(px4_incl, abs=1.5) and strength == pytest.approx(px4_strength, abs=0.01)
    assert math.copysign(1, d) == math.copysign(1, lat)  # down in the north, up in the south


def test_px4s_hover_command_holds_altitude_and_disarm_drops_thrust(running):
    b = running.bridge
    px4 = running.px4()
    px4.start_lockstep()
    px4.fly(100, armed=False)  # settle on the ground
    px4.fly(150, 1.2 * HOVER)  # +20 % thrust for 0.6 s: lift off
    px4.fly(150, 0.8 * HOVER)  # -20 % for 0.6 s: the climb rate is nearly back to zero
    z0, v0 = b.plant.position[2], b.plant.velocity[2]
    assert z0 > b.params.uav.gear_height + 0.2 and abs(v0) < 0.05
    px4.fly(250, HOVER)  # PX4's hover command for one second: no vertical acceleration (1 % of g)
    assert b.plant.velocity[2] == pytest.approx(v0, abs=0.1)
    assert b.plant.position[2] == pytest.approx(z0 + v0 * 1.0, abs=0.05)
    falling = px4.fly(25, armed=False)  # disarmed: PX4 sends zeros
    assert np.all(b.thrusts == 0)
    assert abs(axes(falling, ACC_FIELDS, "zacc").mean()) < 0.1  # free fall
    px4.close()


def test_a_px4_user_pulls_a_tendon_with_do_set_actuator(fmus):
    """MAV_CMD_DO_SET_ACTUATOR param1 = 0.2 (tendon 1 at 60 % of F_max), param2-3 = -1 (slack),
    through pwm_out_sim's Offboard Actuator Set outputs: the arm bends towards tendon 1."""
    r = Running(fmus, ground=False)
    try:
        px4 = r.px4()
        px4.start_lockstep()
        px4.fly(100, HOVER, actuator_set=(0.2, -1.0, -1.0, math.nan, math.nan, math.nan))
        np.testing.assert_allclose(r.bridge.tensions, [0.6 * r.bridge.params.tendons.max_tension, 0, 0], atol=0.01)
        ux, uy = r.bridge.plant.xi[6:8]
        assert ux > 1e-3 and abs(uy) < 0.1 * ux  # tendon 1 lies at beta = 0 (the ux direction)
        px4.close()
    finally:
        r.close()


def test_a_full_tendon_pull_in_hover_meets_the_end_stop_and_the_sensors_go_on(fmus):
    """The issue's case, measured with a real PX4: DO_SET_ACTUATOR (1, -1, -1), docs/px4.md's
    example (tendon 1 at the full 14 N), in hover. The arm overshoots into its end stop at
    arm.max_bending and rests just short of it (14 N hold 3.11 rad); no step is refused and
    every HIL_SENSOR carries the IMU, for 1.5 s."""
    r = Running(fmus, ground=False)
    try:
        px4 = r.px4()
        px4.start_lockstep()
        limit = r.bridge.params.arm.max_bending
        peak = 0.0
        for _ in range(375):  # 1.5 s
            sensor = px4.fly(1, HOVER, actuator_set=(1.0, -1.0, -1.0, math.nan, math.nan, math.nan))[0]
            assert r.bridge.plant.refusal is None and sensor.fields_updated & 0x3F == 0x3F
            peak = max(peak, math.hypot(*r.bridge.plant.xi[6:8]))
        np.testing.assert_allclose(r.bridge.tensions, [r.bridge.params.tendons.max_tension, 0, 0])
        assert limit < peak < limit + 0.2  # into the stop, held
        assert r.bridge.stats.refused_steps == 0
        px4.close()
    finally:
        r.close()


def test_noise_off_is_warned_about(fmus, caplog):
    with caplog.at_level(logging.WARNING, logger="acms.bridge.px4"):
        PX4Bridge(fmus / "ACMSPlant.fmu", port=0, sensors=SensorParams()).close()
    assert "stale" in caplog.text
    with pytest.raises(ValueError, match="lockstep timeout"):
        PX4Bridge(fmus / "ACMSPlant.fmu", port=0, lockstep_timeout_s=0.0)


def test_cli_sets_noise_and_lockstep_timeout():
    from acms_fmu.cli import build_parser

    args = build_parser().parse_args(["bridge", "px4", "--sensor-noise", "0", "--lockstep-timeout", "0.05"])
    assert (args.sensor_noise, args.lockstep_timeout) == (0.0, 0.05)
    defaults = build_parser().parse_args(["bridge", "px4"])
    assert defaults.sensor_noise == 1.0 and defaults.lockstep_timeout is None  # None: the bridge's 0.1 s


def test_reconnect_resets_and_locksteps_again(running):
    b = running.bridge
    px4 = running.px4()
    px4.start_lockstep()
    px4.fly(20)
    px4.close()
    deadline = time.monotonic() + 5
    while b.stats.connections < 1 or b.lockstep:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    again = running.px4()
    first = again.next()
    assert first is not None and first.time_usec == STEP_US  # reset by default
    again.start_lockstep()
    sensors = again.fly(10)
    assert np.all(np.diff([m.time_usec for m in sensors]) == STEP_US)
    assert b.stats.connections == 2
    again.close()


def test_malformed_bytes_and_unknown_messages_are_ignored(running):
    px4 = running.px4()
    px4.start_lockstep()
    px4.fly(5)
    rng = np.random.default_rng(1)
    px4.sock.sendall(bytes(rng.integers(0, 256, 3000, dtype=np.uint8)))  # noise
    px4.sock.sendall(px4.mav.heartbeat_encode(2, 12, 0, 0, 3).pack(px4.mav)[:7])  # truncated frame
    px4.send(px4.mav.named_value_float_encode(0, b"x", 1.0))  # a message the bridge does not use
    sensors = px4.fly(20)
    assert np.all(np.diff([m.time_usec for m in sensors]) == STEP_US)
    assert running.bridge.stats.bad_data > 0 and running.bridge.stats.unknown_messages >= 1
    px4.close()


def test_floods_foreign_ids_and_bad_controls(running):
    b = running.bridge
    px4 = running.px4()
    px4.start_lockstep()
    stranger = mavlink.MAVLink(None, srcSystem=42, srcComponent=9)
    flood = b"".join(stranger.heartbeat_encode(1, 3, 0, 0, 0).pack(stranger) for _ in range(2000))
    px4.sock.sendall(flood)  # another system id, two thousand times
    sensors = [px4.cycle([float("nan")] * N_SIM_OUTPUTS) for _ in range(5)]  # NaN controls count as zero
    assert np.all(b.thrusts == 0)
    px4.cycle([7.0] * N_SIM_OUTPUTS)  # out of range: clipped to full thrust and tension
    assert np.allclose(b.thrusts, b.params.rotors.max_thrust) and np.allclose(b.tensions, b.params.tendons.max_tension)
    more = px4.fly(5)
    assert np.all(np.diff([m.time_usec for m in sensors + more]) > 0)
    px4.close()


def test_continue_on_reconnect_keeps_the_vehicle(fmus):
    r = Running(fmus, reset_on_reconnect=False)
    try:
        px4 = r.px4()
        px4.start_lockstep()
        last = px4.fly(10)[-1].time_usec
        px4.close()
        deadline = time.monotonic() + 5
        while r.bridge.lockstep and time.monotonic() < deadline:
            time.sleep(0.01)
        again = r.px4()
        assert again.next().time_usec == last  # no reset, and no step without actuators
        again.close()
    finally:
        r.close()


def test_speed_paces_the_lockstep_and_counts_where_time_goes(fmus):
    """speed = 1: simulated time never runs ahead of the wall clock since the lockstep began
    (as Gazebo's real-time factor paces PX4: a bridge that fell behind, on a loaded machine,
    catches up, so a window that starts behind may run faster than the wall); the stats split
    the wall-clock time into stepping, waiting for PX4 and pacing."""
    r = Running(fmus, speed=1.0)
    try:
        px4 = r.px4()
        started = time.monotonic()
        px4.start_lockstep()
        first = px4.fly(10, HOVER)  # pacing starts with the lockstep
        window = time.monotonic()
        sensors = px4.fly(250, HOVER)
        now = time.monotonic()
        elapsed, window = now - started, now - window
        px4.close()
    finally:
        r.close()
    assert (sensors[-1].time_usec - first[-1].time_usec) * 1e-6 == pytest.approx(1.0, abs=0.01)  # 250 steps
    simulated = (sensors[-1].time_usec - first[0].time_usec) * 1e-6
    assert elapsed >= simulated - 0.01
    st = r.bridge.stats
    assert st.step_s > 0 and st.wait_s > 0 and st.pace_s > 0
    assert st.lockstep_s >= window and st.step_s + st.wait_s + st.pace_s < st.lockstep_s


def test_speed_must_be_a_finite_number_not_below_zero(fmus):
    for speed in (-1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="speed"):
            PX4Bridge(fmus / "ACMSPlant.fmu", port=0, speed=speed)


def test_no_state_vectors_sends_only_what_px4_reads(fmus):
    """state_vectors off (--no-state-vectors): no DEBUG_VECT, six messages fewer a step."""
    r = Running(fmus, state_vectors=False)
    try:
        px4 = r.px4()
        px4.start_lockstep()
        px4.fly(50, HOVER)
        px4.close()
    finally:
        r.close()
    assert "DEBUG_VECT" not in r.bridge.stats.sent and r.bridge.stats.sent["HIL_SENSOR"] > 50

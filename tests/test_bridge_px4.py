"""The PX4 simulator API against a PX4 stand-in: a TCP client that does what PX4 does
(heartbeat, message-interval request, one HIL_ACTUATOR_CONTROLS per HIL_SENSOR, arming).
Everything on 127.0.0.1, every wait bounded."""
import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from bridge.px4 import PX4Bridge, hover_control
from acms_fmu.sensors import SensorParams, isa


class StandIn:
    def __init__(self, port):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.queue = []
        self.send(self.mav.heartbeat_encode(2, 12, 0, 0, 3))
        self.send(self.mav.command_long_encode(0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5000, 0, 0, 0, 0, 0))

    def send(self, msg):
        self.sock.sendall(msg.pack(self.mav))

    def next(self, kind="HIL_SENSOR", timeout=5.0):
        end = time.monotonic() + timeout
        while True:
            for i, m in enumerate(self.queue):
                if m.get_type() == kind:
                    return self.queue.pop(i)
            left = end - time.monotonic()
            if left <= 0:
                return None
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                return None
            if not data:
                return None
            self.queue += self.mav.parse_buffer(data) or []

    def start_lockstep(self, mode=0):
        """The first actuator message ends the free-run; sensors already in flight are
        drained so that from here on each actuator message is answered by one HIL_SENSOR."""
        self.send(self.mav.hil_actuator_controls_encode(0, [0.0] * 16, mode, 1))
        while self.next(timeout=0.15) is not None:
            pass
        self.queue = [m for m in self.queue if m.get_type() != "HIL_SENSOR"]

    def lockstep(self, control, n, mode=128, tendons=(0.0, 0.0, 0.0)):
        """n PX4 cycles: actuators out, the next HIL_SENSOR in; returns the sensors."""
        out = []
        for _ in range(n):
            controls = [control] * 8 + list(tendons) + [0.0] * 5
            self.send(self.mav.hil_actuator_controls_encode(0, controls, mode, 1))
            m = self.next()
            assert m is not None, "no HIL_SENSOR in lockstep"
            out.append(m)
        return out

    def close(self):
        self.sock.close()


@pytest.fixture()
def bridge(fmus):
    b = PX4Bridge(fmus / "ACMSPlant.fmu", port=0, actuator_timeout_s=0.2)
    stop = threading.Event()
    th = threading.Thread(target=b.serve, args=(stop,), daemon=True)
    th.start()
    assert b.bound.wait(10)
    yield b
    stop.set()
    th.join(5)
    b.close()


def test_lockstep_clock_and_no_advance_without_actuators(bridge):
    px4 = StandIn(bridge.port)
    first = px4.next()
    px4.start_lockstep()
    # every sensor at t = 0: accel, gyro, mag, abs_pressure, pressure_alt, temperature (no airspeed,
    # so no diff_pressure bit)
    assert first.time_usec == 0 and first.fields_updated == 0x1FFF & ~(1 << 10)
    sensors = px4.lockstep(0.0, 100)
    assert np.all(np.diff([m.time_usec for m in sensors]) == 4000)
    steps = bridge.stats.steps
    time.sleep(0.4)  # PX4 is late: the simulation must wait
    assert bridge.stats.steps == steps
    assert bridge.stats.late_actuator_warnings >= 1
    px4.queue = [m for m in px4.queue if m.get_type() != "HIL_SENSOR"]
    nxt = px4.lockstep(0.0, 1)[0]
    assert nxt.time_usec == sensors[-1].time_usec + 4000
    px4.close()


def test_vehicle_at_rest_reads_gravity_baro_and_gps_at_home(bridge):
    px4 = StandIn(bridge.port)
    px4.start_lockstep()
    sensors = px4.lockstep(0.0, 250, mode=0)  # disarmed, one second on the ground
    last = sensors[-1]
    assert last.zacc == pytest.approx(-9.80665, abs=0.02)
    assert abs(last.xacc) < 0.01 and abs(last.yacc) < 0.01
    baro = [m for m in sensors if m.fields_updated & (1 << 9)]
    assert 40 <= len(baro) <= 60  # 50 Hz
    home = SensorParams()
    gear = bridge.params.uav.gear_height
    assert baro[-1].pressure_alt == pytest.approx(home.home_alt_m + gear, abs=0.05)
    assert baro[-1].abs_pressure == pytest.approx(isa(home.home_alt_m + gear)[0], abs=0.01)
    gps = px4.next("HIL_GPS")
    assert gps.fix_type == 3
    assert gps.lat == pytest.approx(home.home_lat_deg * 1e7, abs=2) and gps.lon == pytest.approx(home.home_lon_deg * 1e7, abs=2)
    assert gps.alt == pytest.approx((home.home_alt_m + gear) * 1000, abs=20)
    state = px4.next("HIL_STATE_QUATERNION")
    assert state is not None and state.attitude_quaternion[0] == pytest.approx(math.sqrt(0.5), abs=1e-6)  # ENU yaw 0 = east
    px4.close()


def test_hover_thrust_keeps_altitude_and_disarm_drops_thrust(bridge):
    px4 = StandIn(bridge.port)
    u = hover_control(bridge.params, bridge.mapping)
    px4.start_lockstep()
    px4.lockstep(0.0, 100, mode=0)  # settle on the ground (free-run before lockstep varies in length)
    px4.lockstep(math.sqrt(1.2) * u, 150)  # +20 % thrust for 0.6 s: lift off
    px4.lockstep(math.sqrt(0.8) * u, 150)  # -20 % for 0.6 s: the climb rate is nearly back to zero
    z0, v0 = bridge.plant.position[2], bridge.plant.velocity[2]
    assert z0 > bridge.params.uav.gear_height + 0.2 and abs(v0) < 0.05
    hover = px4.lockstep(u, 250)  # hover thrust for one second: no vertical acceleration
    assert bridge.plant.velocity[2] == pytest.approx(v0, abs=2e-3)
    assert bridge.plant.position[2] == pytest.approx(z0 + v0 * 1.0, abs=2e-3)
    assert hover[-1].zacc == pytest.approx(-9.80665, abs=0.01)
    falling = px4.lockstep(u, 25, mode=0)  # disarmed: all outputs zero
    assert np.all(bridge.thrusts == 0)
    assert abs(falling[-1].zacc) < 0.05  # free fall
    px4.close()


def test_reconnect_resets_and_locksteps_again(bridge):
    px4 = StandIn(bridge.port)
    px4.start_lockstep()
    px4.lockstep(0.0, 20)
    px4.close()
    deadline = time.monotonic() + 5
    while bridge.stats.connections < 1 or bridge.lockstep:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    again = StandIn(bridge.port)
    first = again.next()
    assert first is not None and first.time_usec == 0  # reset by default
    again.start_lockstep()
    sensors = again.lockstep(0.0, 10)
    assert np.all(np.diff([m.time_usec for m in sensors]) == 4000)
    assert bridge.stats.connections == 2
    again.close()


def test_malformed_bytes_and_unknown_messages_are_ignored(bridge):
    px4 = StandIn(bridge.port)
    px4.start_lockstep()
    px4.lockstep(0.0, 5)
    rng = np.random.default_rng(1)
    px4.sock.sendall(bytes(rng.integers(0, 256, 3000, dtype=np.uint8)))  # noise
    px4.sock.sendall(px4.mav.heartbeat_encode(2, 12, 0, 0, 3).pack(px4.mav)[:7])  # truncated frame
    px4.send(px4.mav.named_value_float_encode(0, b"x", 1.0))  # a message the bridge does not use
    sensors = px4.lockstep(0.0, 20)
    assert np.all(np.diff([m.time_usec for m in sensors]) == 4000)
    assert bridge.stats.bad_data > 0 and bridge.stats.unknown_messages >= 1
    px4.close()


def test_floods_foreign_ids_and_bad_controls(bridge):
    px4 = StandIn(bridge.port)
    px4.start_lockstep()
    stranger = mavlink.MAVLink(None, srcSystem=42, srcComponent=9)
    flood = b"".join(stranger.heartbeat_encode(1, 3, 0, 0, 0).pack(stranger) for _ in range(2000))
    px4.sock.sendall(flood)  # another system id, two thousand times
    sensors = px4.lockstep(float("nan"), 5)  # NaN controls count as zero
    assert np.all(bridge.thrusts == 0)
    px4.lockstep(7.0, 1)  # out of range: clipped to full thrust
    assert np.allclose(bridge.thrusts, bridge.params.rotors.max_thrust)
    more = px4.lockstep(0.0, 5)
    assert np.all(np.diff([m.time_usec for m in sensors + more[-5:]]) > 0)
    px4.close()


def test_continue_on_reconnect_keeps_the_vehicle(fmus):
    b = PX4Bridge(fmus / "ACMSPlant.fmu", port=0, reset_on_reconnect=False)
    stop = threading.Event()
    th = threading.Thread(target=b.serve, args=(stop,), daemon=True)
    th.start()
    assert b.bound.wait(10)
    try:
        px4 = StandIn(b.port)
        px4.start_lockstep()
        last = px4.lockstep(0.0, 10)[-1].time_usec
        px4.close()
        deadline = time.monotonic() + 5
        while b.lockstep and time.monotonic() < deadline:
            time.sleep(0.01)
        again = StandIn(b.port)
        first = again.next()
        assert first.time_usec == last > 0  # no reset, and no step without actuators
        again.close()
    finally:
        stop.set()
        th.join(5)
        b.close()

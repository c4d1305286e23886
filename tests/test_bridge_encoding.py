"""What the links share: MAVLink encoding (endpoints, counted sends, units, state vectors)
and the actuator mapping both ways."""

import numpy as np
import pytest

from acms_fmu import ACMSParams
from acms_fmu.bridge.encoding import (
    STATE_VECTOR_NAMES,
    Outbox,
    endpoint,
    global_int,
    state_from_vectors,
    state_vector_messages,
    velocity_ned_cm_s,
)
from acms_fmu.bridge.mapping import ARMED, ActuatorMapping
from acms_fmu.bridge.wire import parse_datagram


def test_state_vectors_cross_the_wire_as_float32():
    rng = np.random.default_rng(3)
    xi, xi_dot, q1, q2 = rng.normal(size=8), rng.normal(size=8), 0.3, -0.2
    mav, sent = endpoint(1, 51), []
    Outbox(mav).send(sent.append, state_vector_messages(mav, 4000, xi, xi_dot, q1, q2))
    msgs = parse_datagram(sent[0])
    assert [m.name for m in msgs] == list(STATE_VECTOR_NAMES) and all(m.time_usec == 4000 for m in msgs)
    got_xi, got_xi_dot = state_from_vectors({m.name: (m.x, m.y, m.z) for m in msgs})
    np.testing.assert_allclose(got_xi, xi.astype(np.float32), rtol=0, atol=0)
    np.testing.assert_allclose(got_xi_dot, xi_dot.astype(np.float32), rtol=0, atol=0)
    assert (msgs[2].z, msgs[5].z) == (np.float32(q1), np.float32(q2))


def test_every_message_sent_takes_the_next_sequence_number():
    """MAVLink receivers (pymavlink's packet-loss count, MAVProxy's link stats) read a gap in
    seq as lost packets: an endpoint numbers its messages 0, 1, 2, ... and wraps at 256."""
    mav = endpoint(1, 1)
    box, frames = Outbox(mav), []
    for _ in range(100):  # 300 messages: past the wrap
        box.send(
            frames.append,
            [mav.heartbeat_encode(2, 12, 0, 0, 4), mav.system_time_encode(1, 2), mav.heartbeat_encode(2, 12, 0, 0, 4)],
        )
    seqs = [m.get_seq() for frame in frames for m in parse_datagram(frame)]
    assert seqs == [k % 256 for k in range(300)]


def test_outbox_counts_only_what_the_transport_took():
    mav = endpoint(1, 1)
    box = Outbox(mav)
    frames = []
    box.send(
        frames.append,
        [mav.heartbeat_encode(2, 12, 0, 0, 4), mav.heartbeat_encode(2, 12, 0, 0, 4), mav.system_time_encode(1, 2)],
    )
    assert box.sent == {"HEARTBEAT": 2, "SYSTEM_TIME": 1}
    assert [m.get_type() for m in parse_datagram(frames[0])] == ["HEARTBEAT", "HEARTBEAT", "SYSTEM_TIME"]

    def refused(frame):
        raise ConnectionResetError("peer gone")

    with pytest.raises(OSError):
        box.send(refused, [mav.heartbeat_encode(2, 12, 0, 0, 4)])
    assert box.sent == {"HEARTBEAT": 2, "SYSTEM_TIME": 1}


def test_outbox_saturates_what_it_packs():
    mav = endpoint(1, 1)
    frames = []
    # vx in cm/s is an int16: 500 m/s does not fit and is sent as its largest value
    Outbox(mav).send(
        frames.append, [mav.global_position_int_encode(0, 0, 0, 0, 0, *velocity_ned_cm_s([0.0, 500.0, 0.0]), 0)]
    )
    (msg,) = parse_datagram(frames[0])
    assert (msg.vx, msg.vy, msg.vz) == (32767, 0, 0)


def test_units():
    assert global_int(47.5, 8.25, 488.0) == (475000000.0, 82500000.0, 488000.0)
    np.testing.assert_allclose(velocity_ned_cm_s([1.0, 2.0, 3.0]), [200.0, 100.0, -300.0])  # ENU to NED


def test_controls_invert_the_mapping():
    p = ACMSParams()
    mapping = ActuatorMapping.from_params(p, (10, 11, 12))
    assert (mapping.n_rotors, mapping.max_thrust, mapping.max_tension) == (
        p.rotors.count,
        p.rotors.max_thrust,
        p.tendons.max_tension,
    )
    thrusts = np.linspace(0.0, p.rotors.max_thrust, p.rotors.count)
    tensions = np.array([0.0, 0.5, 1.0]) * p.tendons.max_tension
    controls = mapping.controls(thrusts, tensions)
    assert len(controls) == 16 and controls[8] == controls[9] == 0.0  # channels neither rotors nor tendons
    got_thrusts, got_tensions = mapping.apply(controls, ARMED)
    np.testing.assert_allclose(got_thrusts, thrusts, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got_tensions, tensions, rtol=1e-12, atol=1e-12)

"""The real PX4 flies the plant through the bridge (tests/px4_sitl.py starts and stops both):
boot and preflight, takeoff-hover-land, a mission uploaded as QGroundControl does, tendon
commands through MAV_CMD_DO_SET_ACTUATOR while hovering, and offboard position setpoints.
Each flight boots its own PX4 instance, checks PX4's own view (its log lines, its shell, its
flight log) against the plant's truth (the bridge's --record) and stops both processes.

Times are PX4's simulated clock (the lockstep runs as fast as both sides can); wall-clock
timeouts only bound a hung run. Skipped without the PX4 SITL archive (ACMS_PX4_SITL)."""

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

import px4_sitl
from acms_fmu import ACMSParams
from acms_fmu.bridge.airframe import px4_airframe
from acms_fmu.bridge.frames import geodetic_from_enu, quat_enu_flu_to_ned_frd
from acms_fmu.bridge.mapping import ActuatorMapping
from px4_standin import parse_airframe

pytestmark = pytest.mark.skipif(px4_sitl.archive() is None, reason=px4_sitl.why_no_archive())

PARAMS = ACMSParams()
HOME = (47.397742, 8.545594, 488.0)  # the bridge's default --home (PX4's SITL home)
SPEED_FACTOR = "5"  # PX4_SIM_SPEED_FACTOR: the loss timeouts (rcS) in simulated time for our wall-clock heartbeats
TAKEOFF_HEIGHT = 2.5  # m: PX4's MIS_TAKEOFF_ALT, the default of NAV_TAKEOFF without an altitude
# m: the true hover height around the takeoff height: PX4 holds its estimate, which is off the
# truth by EKF2's height wander (ESTIMATE_TOLERANCE), home's included
HEIGHT_TOLERANCE = 0.4
HOVER_STD = 0.15  # m: the true height's standard deviation in a hover
POSITION_HOLD = 0.5  # m: horizontal drift allowed while hovering (tendon commands included)
# m: PX4's local position vs the plant's truth from arming on, the offset at rest removed; vertical:
# EKF2's baro/GPS height wanders by about 0.2 m with the sensors' noise even at rest
ESTIMATE_TOLERANCE = {"x": 0.3, "y": 0.3, "z": 0.5}
SETTLE_S = 3.0  # s (simulated) after reaching the takeoff height before the hover is measured
HOVER_S = 5.0
SETPOINT_PERIOD_S = 0.05  # 20 Hz of simulated time, as an offboard companion computer sends
SQUARE_SIDE = 1.0  # m
CORNER_HOLD_S = 5.0  # s (simulated) at each corner of the offboard square
# m: the truth's distance to a corner at the end of its hold; PX4 flies its estimate, whose
# horizontal error (the GPS noise, up to ESTIMATE_TOLERANCE) enters at the start and at the corner
CORNER_TOLERANCE = 0.4
# issue 21's world for PX4: the helix-turbulence scenario's rotor lag, drag and wind
WORLD_ARGS = [
    "--set",
    "plant.rotors.time_constant=0.02",
    "--set",
    "plant.rotors.drag_coefficient=1.2e-4",
    "--set",
    "plant.uav.frontal_area=[0.04,0.04,0.12]",
    "--set",
    "plant.arm.drag_coefficient=1.2",
    "--wind",
    "mean=[2,0,0]",
    "--wind",
    "turbulence.intensity=3",
]
HELIX = {"radius": 4.0, "period": 15.0, "climb": 0.2}  # m, s, m/s: the paper's helix, one turn
HELIX_TOLERANCE = (
    1.0  # m: the truth's largest distance to the helix (PX4's position loop lags a moving setpoint; measured 0.59)
)
MISSION_SIDE = 4.0  # m: the mission's square of four waypoints
ACCEPTANCE_RADIUS = 0.5  # m: each waypoint's (MISSION_ITEM_INT param2)
MISSION_CROSS_TRACK = 1.0  # m: the base's horizontal distance to the waypoint path
TENDON_STEP_S = 1.0  # s (simulated) per tendon command
SWEEP = np.linspace(-1.0, 1.0, 9)
FULL_PULL = (1.0, -1.0, -1.0)  # tendon 1 pulled fully, 2 and 3 slack
# s: PX4's UTC against this machine's clock: the run is ahead by its simulated time beyond the
# wall-clock time it took, a minute at most here
UTC_TOLERANCE_S = 60.0
# deg: PX4's heading vs the truth. Measured: 0.3-0.6 deg at rest (PX4's declination table and
# the World Magnetic Model the magnetometer reads differ by 0.4 deg at home), wandering up to
# 2.0-3.3 deg in flight over nine hover flights, most while climbing or descending (EKF2's,
# not the sensors': the gyro integrates to the plant's attitude within 0.05 deg over 4 s of
# motion); the flights differ because PX4 takes the GCS's commands at wall-clock times
HEADING_TOLERANCE_DEG = 5.0


@pytest.fixture()
def sitl(tmp_path, fmus):
    s = px4_sitl.Sitl(
        px4_sitl.archive(), tmp_path, fmus / "ACMSPlant.fmu", px4_env={"PX4_SIM_SPEED_FACTOR": SPEED_FACTOR}
    )
    yield s
    s.stop()


@pytest.fixture()
def gcs(sitl):
    ready_line = sitl.px4.wait_for(r"Ready for takeoff", px4_sitl.START_TIMEOUT_S)
    link = sitl.gcs()
    link.wait(lambda l: "HEARTBEAT" in l.newest and l.local_position(), px4_sitl.WALL_TIMEOUT_S, "PX4's telemetry")
    link.ready_s = link.boot_s  # PX4's time once ready for takeoff: health is checked from then on
    link.ready_line = ready_line  # and its console from this line on
    yield link
    link.close()


# --- helpers ---------------------------------------------------------------------------
def window(t, values, start: float, end: float):
    sel = (t >= start) & (t <= end)
    return values[sel]


def px4_topics(sitl, *topics):
    """PX4's flight log (read after PX4 stopped, so the file is complete): {topic: data}."""
    from pyulog import ULog

    sitl.stop()
    logs = sitl.ulogs()
    assert logs, f"no ULog under {sitl.root}"
    ulog = ULog(str(logs[-1]), list(topics))
    return {d.name: d.data for d in ulog.data_list if d.multi_id == 0}


def assert_px4_healthy(sitl, topics: dict, gcs) -> None:
    """From ready for takeoff on (before, the estimator is still converging): no unsafe
    failsafe flag and no EKF2 fault in PX4's log, and no fault line on its console."""

    def after(topic):
        data = topics[topic]
        sel = data["timestamp"] * 1e-6 >= gcs.ready_s
        return {k: v[sel] for k, v in data.items()}

    flags = after("failsafe_flags")
    assert len(flags["timestamp"]), "no failsafe_flags logged"
    raised = [f for f in px4_sitl.UNSAFE_FAILSAFE_FLAGS if np.any(flags[f])]
    assert not raised, f"failsafe flags raised: {raised}"
    status = after("estimator_status_flags")
    faults = [k for k in status if k.startswith("fs_") and np.any(status[k])]
    assert not faults, f"EKF2 fault flags: {faults}"
    assert not np.any(after("estimator_status")["filter_fault_flags"])
    faults = sitl.fault_lines(gcs.ready_line)
    assert not faults, faults


HEALTH_TOPICS = (
    "failsafe_flags",
    "estimator_status_flags",
    "estimator_status",
    "vehicle_local_position",
    "vehicle_attitude",
)


def assert_estimate_follows_truth(truth, topics, since: float) -> dict:
    """PX4's local position (NED) against the plant's (ENU) from PX4's time `since` (s) on,
    each axis's constant offset (the EKF origin's GPS noise) removed; returns the largest errors."""
    lp = topics["vehicle_local_position"]
    t = lp["timestamp"] * 1e-6
    sel = (t > since) & (t < truth["time_s"][-1])
    errors = {}
    for px4_axis, truth_axis, sign in (("x", "position_y", 1), ("y", "position_x", 1), ("z", "position_z", -1)):
        est = sign * lp[px4_axis][sel]
        true = np.interp(t[sel], truth["time_s"], truth[truth_axis])
        diff = est - true
        errors[px4_axis] = float(np.max(np.abs(diff - np.median(diff))))
    assert all(errors[a] < ESTIMATE_TOLERANCE[a] for a in errors), errors
    return errors


def yaw_deg(w, x, y, z):
    """Yaw (deg) of quaternions (NED/FRD, arrays)."""
    return np.degrees(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def assert_heading_follows_truth(truth, topics, since: float) -> float:
    """PX4's heading (vehicle_attitude) against the plant's from PX4's time `since` (s) on;
    returns the largest error (deg)."""
    att = topics["vehicle_attitude"]
    t = att["timestamp"] * 1e-6
    sel = (t > since) & (t < truth["time_s"][-1])
    px4 = yaw_deg(*(att[f"q[{k}]"][sel] for k in range(4)))
    rows = np.searchsorted(truth["time_s"], t[sel]).clip(0, len(truth["time_s"]) - 1)
    q = np.array(
        [quat_enu_flu_to_ned_frd(r) for r in np.column_stack([truth[f"quaternion_{c}"][rows] for c in "wxyz"])]
    ).T
    error = (px4 - yaw_deg(*q) + 180.0) % 360.0 - 180.0
    largest = float(np.max(np.abs(error)))
    assert largest < HEADING_TOLERANCE_DEG, f"heading {largest:.2f} deg off the truth"
    return largest


# --- the flights -------------------------------------------------------------------------
def test_boot_preflight_and_estimator(sitl, gcs):
    """Ready for takeoff, `commander check` OK, EKF2 healthy with no fault flag, and the
    airframe's values in effect in PX4."""
    assert "Preflight check: OK" in sitl.shell("commander", "check")
    status = sitl.shell("ekf2", "status")
    assert "healthy" in status and "attitude: 1, local position: 1, global position: 1" in status, status
    flags = sitl.shell("listener", "estimator_status_flags")
    assert "fs_" in flags and not [
        line for line in flags.splitlines() if line.strip().startswith("fs_") and line.strip().endswith("True")
    ], flags
    airframe = parse_airframe(px4_airframe(PARAMS))
    held = {
        **sitl.params("CA_*"),
        **sitl.params("THR_MDL_FAC"),
        **sitl.params("MPC_THR_HOVER"),
        **sitl.params("PWM_MAIN_FUNC*"),
        **sitl.params("MAV_TYPE"),
    }
    differ = {k: (v, held.get(k)) for k, v in airframe.items() if held.get(k) != pytest.approx(v, abs=1e-4)}
    assert not differ, f"airframe value vs PX4's: {differ}"


def test_gps_time_is_utc_in_px4(sitl, gcs):
    """PX4's GPS report carries UTC from HIL_GPS (the bridge's wall-clock start plus the
    simulated time), not the simulated time since boot."""
    gps = sitl.listen("sensor_gps")
    assert abs(int(gps["time_utc_usec"]) * 1e-6 - time.time()) < UTC_TOLERANCE_S, gps["time_utc_usec"]


def test_hover_height_and_landing(sitl, gcs):
    """Arm, take off to 2.5 m, hover, land, auto-disarm: the plant's true height, PX4's
    estimate against it, and PX4's health all along."""
    reached = px4_sitl.take_off(sitl, gcs, TAKEOFF_HEIGHT - HEIGHT_TOLERANCE)
    truth = px4_sitl.truth_until(sitl, gcs, reached + SETTLE_S + HOVER_S)
    t, height = truth["time_s"], truth["position_z"] - truth["position_z"][0]
    hover = window(t, height, reached + SETTLE_S, reached + SETTLE_S + HOVER_S)
    print(f"hover {hover.mean():.3f} +- {hover.std():.3f} m (peak {height.max():.3f} m) over {HOVER_S} s")
    assert abs(hover.mean() - TAKEOFF_HEIGHT) < HEIGHT_TOLERANCE and hover.std() < HOVER_STD
    assert height.max() < TAKEOFF_HEIGHT + HEIGHT_TOLERANCE + HOVER_STD  # little overshoot
    px4_sitl.land(sitl, gcs)
    truth = sitl.truth()
    topics = px4_topics(sitl, *HEALTH_TOPICS)
    print("PX4 estimate vs truth, largest errors (m):", assert_estimate_follows_truth(truth, topics, gcs.ready_s))
    print(f"PX4 heading vs truth: {assert_heading_follows_truth(truth, topics, gcs.ready_s):.2f} deg at most")
    assert_px4_healthy(sitl, topics, gcs)


def test_mission_of_four_waypoints(sitl, gcs):
    """A mission uploaded with the mission protocol (MISSION_COUNT, MISSION_ITEM_INT per
    request, MISSION_ACK), flown in AUTO.MISSION: every waypoint reached, the base on the
    path; the arm's tip error to the path logged."""
    t0 = sitl.truth()
    start = np.array([t0["position_x"][0], t0["position_y"][0]])
    corners = [(MISSION_SIDE, 0.0), (MISSION_SIDE, MISSION_SIDE), (0.0, MISSION_SIDE), (0.0, 0.0)]  # north, east
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def item(command, north, east, params=(0.0, 0.0, 0.0, math.nan)):
        lat, lon, _ = geodetic_from_enu(start[0] + east, start[1] + north, 0.0, *HOME)
        return {
            "command": command,
            "frame": rel,
            "x": round(lat * 1e7),
            "y": round(lon * 1e7),
            "z": TAKEOFF_HEIGHT,
            "params": params,
        }

    items = [item(mavlink.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0)]
    items += [item(mavlink.MAV_CMD_NAV_WAYPOINT, n, e, (0.0, ACCEPTANCE_RADIUS, 0.0, math.nan)) for n, e in corners]
    items += [item(mavlink.MAV_CMD_NAV_LAND, 0.0, 0.0)]
    assert gcs.upload_mission(items) == mavlink.MAV_MISSION_ACCEPTED
    assert gcs.set_mode("AUTO", "MISSION") == mavlink.MAV_RESULT_ACCEPTED
    since = len(gcs.received)
    assert gcs.arm() == mavlink.MAV_RESULT_ACCEPTED
    reached = {}
    for seq in range(1, len(corners) + 1):
        gcs.message("MISSION_ITEM_REACHED", px4_sitl.WALL_TIMEOUT_S, since, lambda m, s=seq: m.seq == s)
        reached[seq] = gcs.boot_s
    gcs.wait(lambda l: not l.armed(), px4_sitl.WALL_TIMEOUT_S, "the mission's landing and auto-disarm")
    truth = sitl.truth()
    assert px4_sitl.truth_height(sitl)[1][-1] < px4_sitl.ON_GROUND_M
    # the path from the first waypoint to the last, in the plant's ENU around the start
    path = np.array([(e, n) for n, e in corners]) + start
    sel = (truth["time_s"] >= reached[1]) & (truth["time_s"] <= reached[len(corners)])
    base = np.column_stack([truth["position_x"][sel], truth["position_y"][sel]])
    tip = np.column_stack([truth["tip_x"][sel], truth["tip_y"][sel]])
    base_error, tip_error = distance_to_path(base, path), distance_to_path(tip, path)
    print(
        f"mission: base cross-track max {base_error.max():.3f} m, rms {np.sqrt(np.mean(base_error**2)):.3f} m; "
        f"tip max {tip_error.max():.3f} m, rms {np.sqrt(np.mean(tip_error**2)):.3f} m; "
        f"waypoints reached at {[round(v, 1) for v in reached.values()]} s"
    )
    for k, (x, y) in enumerate(path):  # PX4 accepts a waypoint by its estimate, off the truth by up to its error
        closest = np.min(np.hypot(truth["position_x"] - x, truth["position_y"] - y))
        assert closest < ACCEPTANCE_RADIUS + ESTIMATE_TOLERANCE["x"], f"waypoint {k + 1}: {closest:.2f} m"
    assert base_error.max() < MISSION_CROSS_TRACK
    topics = px4_topics(sitl, *HEALTH_TOPICS)
    print(
        "PX4 estimate vs truth in the mission, largest errors (m):",
        assert_estimate_follows_truth(truth, topics, gcs.ready_s),
    )
    print(
        f"PX4 heading vs truth in the mission: {assert_heading_follows_truth(truth, topics, gcs.ready_s):.2f} deg at most"
    )
    assert_px4_healthy(sitl, topics, gcs)


def test_helix_in_turbulence(tmp_path, fmus):
    """Issue 21 through PX4: the plant with a 20 ms rotor lag, body, rotor and backbone drag
    in 3 m/s Dryden turbulence on a 2 m/s wind (the bridge's --wind), PX4 flies one turn of
    the paper's helix from offboard setpoints at 20 Hz, then lands: it still flies (the base
    within HELIX_TOLERANCE of the helix), with no failsafe and no estimator fault."""
    world = px4_sitl.Sitl(
        px4_sitl.archive(),
        tmp_path,
        fmus / "ACMSPlant.fmu",
        bridge_args=WORLD_ARGS,
        px4_env={"PX4_SIM_SPEED_FACTOR": SPEED_FACTOR},
    )
    try:
        ready_line = world.px4.wait_for(r"Ready for takeoff", px4_sitl.START_TIMEOUT_S)
        gcs = world.gcs()
        try:
            gcs.wait(lambda l: "HEARTBEAT" in l.newest and l.local_position(), px4_sitl.WALL_TIMEOUT_S, "telemetry")
            gcs.ready_s, gcs.ready_line = gcs.boot_s, ready_line
            _fly_helix(world, gcs)
        finally:
            gcs.close()
    finally:
        world.stop()


def _fly_helix(world, gcs) -> None:
    px4_sitl.take_off(world, gcs, TAKEOFF_HEIGHT - HEIGHT_TOLERANCE)
    px4_sitl.hold(gcs, SETTLE_S)
    offboard = world.offboard()
    try:
        offboard.wait(lambda l: l.local_position(), px4_sitl.WALL_TIMEOUT_S, "the offboard link's telemetry")
        x0, y0, z0 = offboard.local_position()  # NED
        r, period, climb = HELIX["radius"], HELIX["period"], HELIX["climb"]
        start = {}

        def helix_ned(now):  # the paper's p_d (ENU: 4 cos - 4, 4 sin, 0.2 t) from where offboard began
            t = now - start.setdefault("t", now) if "go" in start else 0.0
            east, north = r * math.cos(2 * math.pi * t / period) - r, r * math.sin(2 * math.pi * t / period)
            return x0 + north, y0 + east, z0 - climb * t

        stream = px4_sitl.SetpointStream(offboard, helix_ned, SETPOINT_PERIOD_S)
        try:
            px4_sitl.hold(offboard, 1.0)  # PX4 enters OFFBOARD only with setpoints already coming
            assert offboard.set_mode("OFFBOARD") == mavlink.MAV_RESULT_ACCEPTED
            offboard.wait(lambda l: l.in_mode("OFFBOARD"), px4_sitl.WALL_TIMEOUT_S, "OFFBOARD mode")
            truth0 = world.truth()
            base0 = np.array([truth0[f"position_{a}"][-1] for a in "xyz"])  # ENU
            start["go"] = True
            px4_sitl.hold(offboard, period)
            t_go = start["t"]
            truth = px4_sitl.truth_until(world, offboard, t_go + period)
            px4_sitl.land(world, gcs)  # with the setpoints still coming
        finally:
            stream.stop()
    finally:
        offboard.close()
    s = np.linspace(0.0, period, 3000)
    path = base0 + np.column_stack(
        [r * np.cos(2 * np.pi * s / period) - r, r * np.sin(2 * np.pi * s / period), climb * s]
    )
    sel = (truth["time_s"] >= t_go) & (truth["time_s"] <= t_go + period)
    base = np.column_stack([truth[f"position_{a}"][sel] for a in "xyz"])
    error = np.min(np.linalg.norm(base[:, None, :] - path[None, ::10, :], axis=2), axis=1)
    print(
        f"helix in turbulence through PX4: base to helix max {error.max():.3f} m, rms "
        f"{np.sqrt(np.mean(error**2)):.3f} m over {sel.sum()} steps"
    )
    assert sel.sum() > 0.9 * period / 0.004 and error.max() < HELIX_TOLERANCE
    assert_px4_healthy(world, px4_topics(world, *HEALTH_TOPICS), gcs)


def distance_to_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Each 2-D point's distance to the polyline through path's rows (m)."""
    best = np.full(len(points), np.inf)
    for a, b in zip(path[:-1], path[1:]):
        ab = b - a
        s = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + s[:, None] * ab), axis=1))
    return best


def tendon_commands() -> list[tuple[float, float, float]]:
    """A full pull of tendon 1, then each channel swept over -1..1 with the others slack."""
    commands = [FULL_PULL]
    for ch in range(3):
        for v in SWEEP:
            c = [-1.0, -1.0, -1.0]
            c[ch] = float(v)
            commands.append(tuple(c))
    return commands + [(-1.0, -1.0, -1.0)]


def test_tendon_commands_while_hovering(sitl, gcs):
    """MAV_CMD_DO_SET_ACTUATOR (param1-3: the tendons, param7 = 0 the set) during a hover:
    the plant's tensions follow, PX4 stays healthy, the vehicle holds its position, lands."""
    reached = px4_sitl.take_off(sitl, gcs, TAKEOFF_HEIGHT - HEIGHT_TOLERANCE)
    px4_sitl.hold(gcs, SETTLE_S)
    truth = sitl.truth()
    hover_at = np.array([truth["position_x"][-1], truth["position_y"][-1]])
    mapping = ActuatorMapping.from_params(PARAMS)
    start = gcs.boot_s
    for command in tendon_commands():
        assert gcs.command(mavlink.MAV_CMD_DO_SET_ACTUATOR, *command, 0, 0, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
        px4_sitl.hold(gcs, TENDON_STEP_S)
        truth = sitl.truth()
        applied = [truth[f"tension_{k}"][-1] for k in (1, 2, 3)]
        expected = [mapping.tension_for_control(v) for v in command]
        np.testing.assert_allclose(applied, expected, atol=1e-3, err_msg=f"tendon command {command}")
        drift = np.hypot(*(np.column_stack([truth["position_x"], truth["position_y"]])[-1] - hover_at))
        assert drift < POSITION_HOLD, f"{drift:.2f} m from the hover point after {command}"
        assert not sitl.fault_lines(gcs.ready_line), f"after {command}: {sitl.fault_lines(gcs.ready_line)}"
    truth = sitl.truth()
    t, height = truth["time_s"], truth["position_z"] - truth["position_z"][0]
    assert not np.any(truth["refused"]), "the plant refused a step"
    during = window(t, height, start, gcs.boot_s)
    sel = t >= start
    drift = np.hypot(truth["position_x"][sel] - hover_at[0], truth["position_y"][sel] - hover_at[1])
    print(
        f"tendon commands: drift max {drift.max():.3f} m, height {during.min():.2f}..{during.max():.2f} m "
        f"(takeoff reached at {reached:.1f} s)"
    )
    assert drift.max() < POSITION_HOLD and np.all(np.abs(during - TAKEOFF_HEIGHT) < HEIGHT_TOLERANCE + HOVER_STD)
    px4_sitl.land(sitl, gcs)
    assert_px4_healthy(sitl, px4_topics(sitl, *HEALTH_TOPICS), gcs)


def test_offboard_square(sitl, gcs):
    """SET_POSITION_TARGET_LOCAL_NED at 20 Hz on PX4's offboard link, OFFBOARD mode, a 1 m
    square: the plant reaches each corner."""
    px4_sitl.take_off(sitl, gcs, TAKEOFF_HEIGHT - HEIGHT_TOLERANCE)
    px4_sitl.hold(gcs, SETTLE_S)
    offboard = sitl.offboard()
    try:
        offboard.wait(lambda l: l.local_position(), px4_sitl.WALL_TIMEOUT_S, "the offboard link's telemetry")
        x0, y0, z0 = offboard.local_position()
        truth = sitl.truth()
        start = np.array([truth["position_y"][-1], truth["position_x"][-1]])  # north, east
        corners = [(SQUARE_SIDE, 0.0), (SQUARE_SIDE, SQUARE_SIDE), (0.0, SQUARE_SIDE), (0.0, 0.0)]
        stream = px4_sitl.SetpointStream(offboard, (x0, y0, z0), SETPOINT_PERIOD_S)
        try:
            px4_sitl.hold(offboard, 1.0)  # PX4 enters OFFBOARD only with setpoints already coming
            assert offboard.set_mode("OFFBOARD") == mavlink.MAV_RESULT_ACCEPTED
            offboard.wait(lambda l: l.in_mode("OFFBOARD"), px4_sitl.WALL_TIMEOUT_S, "OFFBOARD mode")
            errors = []
            for n, e in corners:
                stream.target = (x0 + n, y0 + e, z0)
                px4_sitl.hold(offboard, CORNER_HOLD_S)
                truth = sitl.truth()
                at = np.array([truth["position_y"][-1], truth["position_x"][-1]]) - start
                errors.append(float(np.hypot(*(at - (n, e)))))
            print(f"offboard square: corner errors {[round(v, 3) for v in errors]} m, setpoints sent {stream.sent}")
            assert max(errors) < CORNER_TOLERANCE
            px4_sitl.land(sitl, gcs)  # with the setpoints still coming: leaving OFFBOARD is no signal loss
        finally:
            stream.stop()
    finally:
        offboard.close()
    assert_px4_healthy(sitl, px4_topics(sitl, *HEALTH_TOPICS), gcs)

"""The real PX4 SITL against the bridge, for tests and benchmarks: unpack the archive, install
the airframe `acms bridge airframe` writes, start the bridge (``acms bridge px4 --record``)
and then PX4 on an instance of their own, talk to PX4 over its MAVLink UDP links and its
shell clients (``bin/px4-<command> --instance i``), read its flight log (ULog), and stop both
processes within a bounded time.

The archive is PX4-Autopilot's ``px4_sitl_default`` build unpacked to ``px4-sitl/`` with
``bin/px4`` and ``etc/`` (see docs/px4.md, "PX4 SITL"); ``ACMS_PX4_SITL`` names it.

Instance i uses TCP 4560 + i (the bridge), UDP 18570 + i (PX4's GCS link), UDP 14580 + i
(its offboard link) and the machine-wide /tmp/px4_lock-i and /tmp/px4-sock-i: an instance is
taken only when all are free. The MAVLink clients send from an ephemeral port to PX4's
local port; PX4 answers to where its link last heard from, so nothing here binds 14550.
"""

from __future__ import annotations

import csv
import fcntl
import math
import os
import re
import signal
import socket
import subprocess
import sys
import tarfile
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink: MAVLink 2 (extension fields)
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

ARCHIVE_ENV = "ACMS_PX4_SITL"
HOW_TO_GET = (
    f"set {ARCHIVE_ENV} to a PX4 SITL archive (px4-sitl/bin/px4 and px4-sitl/etc of PX4-Autopilot's "
    "px4_sitl_default build; docs/px4.md, 'PX4 SITL', says how to build one)"
)
AIRFRAME_FILE = "etc/init.d-posix/airframes/22001_none_acms_octa"
AIRFRAME_ENV = {"PX4_SYS_AUTOSTART": "22001", "PX4_SIM_MODEL": "none_acms_octa", "PX4_SIM_HOSTNAME": "127.0.0.1"}
SIM_PORT, GCS_PORT, OFFBOARD_PORT = 4560, 18570, 14580  # + instance (etc/init.d-posix/px4-rc.mavlink)
INSTANCES = range(5, 10)  # away from the 0 of hand-run sessions
STOP_TIMEOUT_S = 5.0  # SIGTERM, then SIGKILL of the process group after this
START_TIMEOUT_S = 60.0  # the bridge loading its FMU (wall clock)
SHELL_TIMEOUT_S = 10.0
WALL_TIMEOUT_S = 120.0  # s of wall clock for one phase of a flight: longer is a hung run
ON_GROUND_M = 0.05  # m: the truth's height above its start for a landed vehicle
HEARTBEAT_PERIOD_S = 1.0  # a GCS's heartbeat: wall clock, as QGroundControl
GCS_SYSTEM_ID = 255
# PX4's custom mode (px4_custom_mode.h): main mode << 16 | sub mode << 24
MAIN_MODE = {"POSCTL": 3, "AUTO": 4, "OFFBOARD": 6}
AUTO_SUB_MODE = {"TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "LAND": 6}
# the failsafe_flags fields that say the vehicle cannot fly safely (msg/FailsafeFlags.msg);
# the absent RC, the GCS or offboard link before it exists and the mode requirements are not among them
UNSAFE_FAILSAFE_FLAGS = (
    "angular_velocity_invalid",
    "attitude_invalid",
    "local_altitude_invalid",
    "local_position_invalid",
    "local_velocity_invalid",
    "global_position_invalid",
    "fd_critical_failure",
    "fd_esc_arming_failure",
    "fd_imbalanced_prop",
    "fd_motor_failure",
    "battery_unhealthy",
    "geofence_breached",
    "mission_failure",
    "vtol_fixed_wing_system_failure",
    "wind_limit_exceeded",
    "flight_time_limit_exceeded",
    "navigator_failure",
)
# what PX4 prints when it fails safe or finds a fault (commander, failsafe framework, EKF2, the
# health checks: after "Ready for takeoff" a failed check is a fault, before it the estimator converging)
FAULT_LINE = re.compile(r"\b(failsafe|failure|fault|emergency|critical|land now)\b|preflight fail", re.IGNORECASE)


def archive() -> Path | None:
    """The PX4 SITL archive ACMS_PX4_SITL names, None when unset or missing."""
    value = os.environ.get(ARCHIVE_ENV)
    return Path(value) if value and Path(value).is_file() else None


def why_no_archive() -> str:
    """Why archive() is None, and how to get one."""
    value = os.environ.get(ARCHIVE_ENV)
    return f"{ARCHIVE_ENV}={value} is no file: " + HOW_TO_GET if value else HOW_TO_GET


def _port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _lock_free(path: str) -> bool:
    """The PX4 instance lock (px4 main: flock on /tmp/px4_lock-i) is not held."""
    if not os.path.exists(path):
        return True
    with open(path) as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False
        fcntl.flock(f, fcntl.LOCK_UN)
    return True


def instance_is_free(i: int) -> bool:
    return (
        _port_free(SIM_PORT + i, socket.SOCK_STREAM)
        and _port_free(GCS_PORT + i, socket.SOCK_DGRAM)
        and _port_free(OFFBOARD_PORT + i, socket.SOCK_DGRAM)
        and _lock_free(f"/tmp/px4_lock-{i}")
    )


class InstanceTaken(Exception):
    """Another run took the instance between the check and the start."""


def unpack(archive_path: Path, into: Path) -> Path:
    """The archive unpacked into a folder; returns its px4-sitl/ root."""
    with tarfile.open(archive_path) as tar:
        tar.extractall(into, filter="tar")  # keeps the bin/px4-* symlinks
    root = into / "px4-sitl"
    if not (root / "bin" / "px4").is_file():
        raise FileNotFoundError(f"{archive_path} has no px4-sitl/bin/px4")
    return root


PR_SET_PDEATHSIG = 1  # prctl option (linux/prctl.h)


def _die_with_parent() -> None:
    """In the child before exec: SIGKILL when the process that started it dies, so that a
    killed test run leaves no PX4 or bridge behind (their own process group escapes ^C)."""
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


class Process:
    """A child in its own process group whose output lines are kept (and written to a
    file) by a reader thread; stopped with SIGTERM, then SIGKILL, within STOP_TIMEOUT_S,
    and killed with the process that started it."""

    def __init__(self, args, log_path: Path, **popen):
        self.log_path = log_path
        self._log = log_path.open("w")
        self.lines: list[str] = []
        self._new_line = threading.Condition()
        self.proc = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            errors="replace",
            start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform == "linux" else None,
            **popen,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()
            with self._new_line:
                self.lines.append(line.rstrip("\n"))
                self._new_line.notify_all()

    def wait_for(self, pattern: str, timeout: float, start: int = 0) -> int:
        """The index of the first line from `start` on that matches the regex pattern."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = start
        with self._new_line:
            while True:
                for k in range(seen, len(self.lines)):
                    if rx.search(self.lines[k]):
                        return k
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    raise TimeoutError(
                        f"{self.log_path.name}: no line matching {pattern!r} within {timeout} s "
                        f"(exit code {self.proc.poll()}); last lines:\n" + "\n".join(self.lines[-15:])
                    )
                self._new_line.wait(min(left, 0.5))

    def stop(self) -> None:
        if self.proc.poll() is None:
            for sig, wait in ((signal.SIGTERM, STOP_TIMEOUT_S), (signal.SIGKILL, STOP_TIMEOUT_S)):
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self._reader.join(STOP_TIMEOUT_S)
        self._log.close()


def _started(process, ready: str, taken: str) -> None:
    """Wait for the process's ready line; InstanceTaken if it says another run holds the
    instance (the line holding ``taken``), the timeout otherwise."""
    try:
        process.wait_for(ready, START_TIMEOUT_S)
    except TimeoutError:
        if any(taken in line for line in process.lines):
            raise InstanceTaken from None
        raise


class Sitl:
    """The bridge and PX4 on one instance, in a folder of their own (root: the unpacked
    archive, where PX4 runs and writes its log; record: the bridge's CSV of the plant's truth)."""

    def __init__(
        self,
        archive_path: Path,
        workdir: Path,
        fmu: Path,
        instance: int | None = None,
        bridge_args=(),
        px4_env: dict | None = None,
    ):
        self.workdir = Path(workdir)
        self.root = unpack(archive_path, self.workdir)
        acms = str(Path(sys.executable).parent / "acms")
        subprocess.run(
            [acms, "bridge", "airframe", "--out", str(self.root / AIRFRAME_FILE)], check=True, timeout=START_TIMEOUT_S
        )
        self.record = self.workdir / "truth.csv"
        self.bridge: Process | None = None
        self.px4: Process | None = None
        candidates = INSTANCES if instance is None else [instance]
        for i in candidates:
            if not instance_is_free(i):
                continue
            try:
                self._start(acms, fmu, i, bridge_args, px4_env)
                return
            except InstanceTaken:
                self.stop()  # another run's (the free check and the start are not one step): the next
            except BaseException:
                self.stop()
                raise
        raise RuntimeError(f"no free PX4 instance among {list(candidates)} (ports or /tmp/px4_lock-i in use)")

    def _start(self, acms: str, fmu: Path, instance: int, bridge_args, px4_env) -> None:
        self.instance = instance
        # PX4 ignores the state vectors (they are for acms autopilot)
        self.bridge = Process(
            [
                acms,
                "bridge",
                "px4",
                "--instance",
                str(instance),
                "--fmu",
                str(fmu),
                "--no-state-vectors",
                "--record",
                str(self.record),
                *bridge_args,
            ],
            self.workdir / "bridge.log",
        )
        self.px4 = None
        _started(self.bridge, r"waiting for PX4 on", "in use")
        env = {**os.environ, **AIRFRAME_ENV, **(px4_env or {})}
        self.px4 = Process(["./bin/px4", "-d", "-i", str(instance)], self.workdir / "px4.log", cwd=self.root, env=env)
        _started(self.px4, r"Simulator connected", "already running")

    def shell(self, command: str, *args: str) -> str:
        """A PX4 shell command through its client link (bin/px4-<command>), its output."""
        out = subprocess.run(
            [f"./bin/px4-{command}", "--instance", str(self.instance), *args],
            cwd=self.root,
            capture_output=True,
            text=True,
            timeout=SHELL_TIMEOUT_S,
        )
        return out.stdout + out.stderr

    def params(self, pattern: str) -> dict[str, float]:
        """The parameters matching PX4's pattern (e.g. CA_ROTOR*) as PX4 holds them (px4-param show)."""
        out = self.shell("param", "show", pattern)
        return {m.group(1): float(m.group(2)) for m in re.finditer(r"(\w+) \[[^\]]*\] : ([-+0-9.eE]+)", out)}

    def listen(self, topic: str) -> dict[str, str]:
        """One uORB topic's fields (instance 0) as px4-listener prints them, as text."""
        out = self.shell("listener", topic, "-n", "1")
        return dict(re.findall(r"^\s+(\w+): (.*)$", out, re.MULTILINE))

    def gcs(self) -> "Link":
        return Link(GCS_PORT + self.instance, self.instance + 1)

    def offboard(self) -> "Link":
        return Link(OFFBOARD_PORT + self.instance, self.instance + 1)

    def fault_lines(self, start: int = 0) -> list[str]:
        return [line for line in self.px4.lines[start:] if FAULT_LINE.search(line)] if self.px4 else []

    def truth(self) -> dict:
        """The bridge's record as columns (numpy arrays), read while it runs (complete rows)."""
        import numpy as np

        with self.record.open() as f:
            rows = list(csv.reader(f))
        header, rows = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
        data = np.array(rows, dtype=float).reshape(-1, len(header))
        return {name: data[:, k] for k, name in enumerate(header)}

    def ulogs(self) -> list[Path]:
        return sorted(self.root.rglob("*.ulg"), key=lambda p: p.stat().st_mtime)

    def stop(self) -> None:
        for p in (self.px4, self.bridge):  # PX4 first: the bridge then closes its record
            if p is not None:
                p.stop()


def hold(link: "Link", seconds: float) -> None:
    """Wait for `seconds` of PX4's simulated time."""
    until = link.boot_s + seconds
    link.wait(lambda l: l.boot_s >= until, WALL_TIMEOUT_S, f"{seconds} s of simulated time")


def truth_height(sitl: Sitl) -> tuple:
    """(time_s, the base's height above where it started, m) from the bridge's record."""
    t = sitl.truth()
    return t["time_s"], t["position_z"] - t["position_z"][0]


def truth_until(sitl: Sitl, link: "Link", t_end: float) -> dict:
    """The bridge's record once it reaches simulated time t_end (s): the file is flushed every
    record.FLUSH_INTERVAL_S and read whole, so it trails PX4's own messages a little."""
    return link.wait(
        lambda l: (lambda t: t if t["time_s"][-1] >= t_end else None)(sitl.truth()),
        WALL_TIMEOUT_S,
        f"the bridge's record to reach t = {t_end:.1f} s",
    )


def take_off(sitl: Sitl, link: "Link", reached_m: float) -> float:
    """Arm and NAV_TAKEOFF (PX4's default height, MIS_TAKEOFF_ALT), retried until the plant
    climbs; returns the simulated time (s) at which the truth first reached reached_m."""
    if link.arm() != mavlink.MAV_RESULT_ACCEPTED:
        raise RuntimeError("PX4 refused to arm")
    for _ in range(3):  # PX4 may ignore a takeoff sent in the second of arming
        link.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        hold(link, 1.0)
        # taken: PX4 is in AUTO.TAKEOFF (the climb starts slowly, so the height alone missed
        # it, and a second takeoff from the air climbs another MIS_TAKEOFF_ALT)
        if link.in_mode("AUTO", "TAKEOFF") or truth_height(sitl)[1][-1] > ON_GROUND_M:
            break
    link.wait(lambda l: truth_height(sitl)[1][-1] >= reached_m, WALL_TIMEOUT_S, "the takeoff")
    import numpy as np

    t, height = truth_height(sitl)
    return float(t[np.argmax(height >= reached_m)])  # on the truth's clock, not when it was polled


def land(sitl: Sitl, link: "Link") -> None:
    """AUTO.LAND, then PX4 disarms by itself on the ground, where the truth is."""
    if link.set_mode("AUTO", "LAND") != mavlink.MAV_RESULT_ACCEPTED:
        raise RuntimeError("PX4 refused AUTO.LAND")
    link.wait(lambda l: "HEARTBEAT" in l.newest and not l.armed(), WALL_TIMEOUT_S, "landing and auto-disarm")
    height = truth_height(sitl)[1][-1]
    if height >= ON_GROUND_M:
        raise AssertionError(f"disarmed {height:.2f} m above the ground")


class Link:
    """A ground station on one of PX4's MAVLink UDP links: heartbeats at 1 Hz (wall clock),
    every message kept by a receiver thread, the newest of each type at hand."""

    def __init__(self, port: int, target_system: int):
        self.target = target_system
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=GCS_SYSTEM_ID, source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER
        )
        self.newest: dict = {}
        self.received: list = []
        self._changed = threading.Condition()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, daemon=True) for f in (self._beat, self._receive)]
        for t in self._threads:
            t.start()

    def _beat(self) -> None:
        while not self._stop.is_set():
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._stop.wait(HEARTBEAT_PERIOD_S)

    def _receive(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is None or msg.get_type() == "BAD_DATA" or msg.get_srcSystem() != self.target:
                continue
            with self._changed:
                self.newest[msg.get_type()] = msg
                self.received.append(msg)
                self._changed.notify_all()

    def wait(self, condition, timeout: float, what: str):
        """condition(link) -> a true value, waited for up to timeout s (wall clock)."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                value = condition(self)
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{what}: not within {timeout} s")
                self._changed.wait(min(left, 0.5))

    def message(self, kind: str, timeout: float, since: int = 0, where=lambda m: True):
        """The first message of this type received at index `since` or later that satisfies where."""
        return self.wait(
            lambda link: next((m for m in link.received[since:] if m.get_type() == kind and where(m)), None),
            timeout,
            kind,
        )

    @property
    def boot_s(self) -> float:
        """PX4's time since boot (its simulated clock) from its newest time-stamped message, s."""
        times = [
            m.time_boot_ms
            for k, m in list(self.newest.items())
            if k in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")
        ]
        return max(times) * 1e-3 if times else 0.0

    def local_position(self):
        """PX4's LOCAL_POSITION_NED (x, y, z in m), or None before the first."""
        m = self.newest.get("LOCAL_POSITION_NED")
        return None if m is None else (m.x, m.y, m.z)

    def command(self, command: int, *params: float, timeout: float = 5.0, attempts: int = 3) -> int:
        """COMMAND_LONG to the autopilot, retried until a COMMAND_ACK; returns its result."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(attempts):
            since = len(self.received)
            self.conn.mav.command_long_send(self.target, mavlink.MAV_COMP_ID_AUTOPILOT1, command, attempt, *p)
            try:
                return self.message("COMMAND_ACK", timeout / attempts, since, lambda m: m.command == command).result
            except TimeoutError:
                continue
        raise TimeoutError(f"no COMMAND_ACK for command {command} after {attempts} attempts")

    def set_mode(self, main: str, sub: str | None = None) -> int:
        return self.command(
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            MAIN_MODE[main],
            AUTO_SUB_MODE[sub] if sub else 0,
        )

    def arm(self, on: bool = True) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if on else 0.0)

    def armed(self) -> bool:
        hb = self.newest.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def in_mode(self, main: str, sub: str | None = None) -> bool:
        hb = self.newest.get("HEARTBEAT")
        if hb is None:
            return False
        mode = hb.custom_mode
        return (mode >> 16) & 0xFF == MAIN_MODE[main] and (sub is None or mode >> 24 == AUTO_SUB_MODE[sub])

    def upload_mission(self, items: list[dict], timeout: float = 10.0) -> int:
        """The mission protocol as QGroundControl runs it: MISSION_COUNT, then one
        MISSION_ITEM_INT per MISSION_REQUEST_INT (or MISSION_REQUEST), until MISSION_ACK;
        returns the ACK's type. items: command, x, y (degE7), z (m), frame, params 1-4."""
        since = len(self.received)
        self.conn.mav.mission_count_send(
            self.target, mavlink.MAV_COMP_ID_AUTOPILOT1, len(items), mavlink.MAV_MISSION_TYPE_MISSION
        )
        deadline = time.monotonic() + timeout
        while True:
            msg = self.wait(
                lambda link: next(
                    (
                        m
                        for m in link.received[since:]
                        if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                    ),
                    None,
                ),
                max(0.0, deadline - time.monotonic()),
                "the mission handshake",
            )
            since = self.received.index(msg) + 1
            if msg.get_type() == "MISSION_ACK":
                return msg.type
            it = items[msg.seq]
            self.conn.mav.mission_item_int_send(
                self.target,
                mavlink.MAV_COMP_ID_AUTOPILOT1,
                msg.seq,
                it["frame"],
                it["command"],
                0,
                1,
                *it.get("params", (0.0, 0.0, 0.0, math.nan)),
                it["x"],
                it["y"],
                it["z"],
                mavlink.MAV_MISSION_TYPE_MISSION,
            )

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(STOP_TIMEOUT_S)
        self.conn.close()


POSITION_ONLY = (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)


class SetpointStream:
    """SET_POSITION_TARGET_LOCAL_NED to `target` (x, y, z NED, m; or a function of PX4's
    simulated time, s, giving them) every period_s of PX4's simulated time (its clock from
    the link's messages), as a companion computer streams them, from a thread until stopped."""

    def __init__(self, link: Link, target, period_s: float):
        self.link, self.target, self.period_s = link, target if callable(target) else tuple(target), period_s
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        due = self.link.boot_s
        while not self._stop.is_set():
            try:
                self.link.wait(lambda l: self._stop.is_set() or l.boot_s >= due, SHELL_TIMEOUT_S, "PX4's clock")
            except TimeoutError:
                continue
            if self._stop.is_set():
                return
            now = self.link.boot_s
            self.link.conn.mav.set_position_target_local_ned_send(
                int(now * 1e3),
                self.link.target,
                mavlink.MAV_COMP_ID_AUTOPILOT1,
                mavlink.MAV_FRAME_LOCAL_NED,
                POSITION_ONLY,
                *(self.target(now) if callable(self.target) else self.target),
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )
            self.sent += 1
            due = max(due + self.period_s, now)

    def stop(self) -> None:
        self._stop.set()
        with self.link._changed:
            self.link._changed.notify_all()
        self._thread.join(STOP_TIMEOUT_S)

"""The scenario's controller as an external autopilot of PX4's simulator API: our adaptive
sliding mode controller, or ``controller.class`` (a user's controller, as ``acms simulate``
flies it).

It connects to the bridge as PX4 does (TCP client, heartbeat), reads the vehicle's state
after every HIL_SENSOR (the bridge's float32 DEBUG_VECT state vectors, which carry the
arm; HIL_STATE_QUATERNION is quantized to 1 cm and 1 cm/s) and answers each step with
HIL_ACTUATOR_CONTROLS: rotor controls through the inverse motor curve u = sqrt(T / T_max),
tendon controls 2 F / F_max - 1 on the bridge's tendon channels, armed. The helix of the paper
thus flies over MAVLink, bridge and FMU.

The flight is in true lockstep and does not depend on the machine's load. The bridge
free-runs the vehicle at wall-clock pace until its first actuator message, so the state at
which a client first answers depends on how fast the client got there. The autopilot
therefore starts by resetting the plant: on connecting it sends
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and a first actuator message (zero thrust, slack
tendons) in one send; the bridge resets the plant, goes into lockstep, takes one step with
those inputs and sends its COMMAND_ACK with the sensor set of that step. The autopilot
skips everything before the ACK, starts its flight (t = 0) at the set after it, and then
answers every HIL_SENSOR in order, each with the time stamp of the set it answers, none
skipped. A set that is not one step after the one answered means the bridge stepped
without the answer (its lockstep timeout, ``acms bridge px4 --lockstep-timeout``): such
held steps are counted in the metrics (``held_steps``) and warned about, since they make
the result depend on timing.

A run that ends early (Ctrl-C, SIGTERM, the bridge gone, no state within
``STATE_TIMEOUT_S``) keeps what it flew: ``metrics["status"]`` says how it ended.
"""

from __future__ import annotations

import logging
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from acms_fmu.sim.output import COMPILE_ESTIMATE_S, COMPLETED, Progress, RunEnd, compiling_notice, run_status
from acms_fmu.sim.report import Recorder, compute_metrics
from acms_fmu.sim.scenario import Scenario

from .encoding import REBOOT_AUTOPILOT, STATE_VECTOR_NAMES, Outbox, endpoint, state_from_vectors
from .mapping import ARMED, ActuatorMapping

log = logging.getLogger("acms.bridge.autopilot")

SYSTEM_ID, COMPONENT_ID = 1, 1  # PX4's address on the simulator link: the autopilot takes its place
BRIDGE_SYSTEM_ID, BRIDGE_COMPONENT_ID = 1, 51  # the bridge's own address (bridge.px4)
STATE_TIMEOUT_S = 10.0  # no state from the bridge for this long (wall-clock s): the run stops
RECEIVE_SLICE_S = 0.2  # the longest one receive blocks: a stop request is seen within it
#: metrics["status"] of a run the bridge ended: it closed the connection or sent no state
STOPPED = "stopped"


class LinkLost(ConnectionError):
    """The bridge closed the connection or sent no state within STATE_TIMEOUT_S."""


class MAVLinkAutopilot:
    def __init__(
        self,
        scenario: Scenario,
        host: str = "127.0.0.1",
        port: int = 4560,
        mapping: ActuatorMapping | None = None,
        step_s: float = 0.004,
    ):
        self.scenario = scenario
        self.mapping = mapping or ActuatorMapping.from_params(scenario.plant)
        self.ctrl = scenario.make_controller()  # the ASMC, or controller.class (its results checked)
        self.traj = scenario.make_trajectory()
        self.host, self.port, self.step_s = host, port, step_s
        self.step_us = int(round(step_s * 1e6))
        self.mav = endpoint(SYSTEM_ID, COMPONENT_ID)
        self.outbox = Outbox(self.mav)
        self.queue: list = []
        self.held_steps = 0  # steps the bridge took without our answer

    def _next_message(self, sock, end: RunEnd):
        """The next message from the bridge, in order; LinkLost when it is gone or silent
        for STATE_TIMEOUT_S, None when a stop was requested."""
        deadline = time.monotonic() + STATE_TIMEOUT_S
        while not self.queue:
            if end.stop:
                return None
            try:
                data = sock.recv(65536)
            except socket.timeout:
                if time.monotonic() > deadline:
                    raise LinkLost(f"no state from the bridge for {STATE_TIMEOUT_S:g} s") from None
                continue
            except ConnectionResetError:
                raise LinkLost("the bridge closed the connection (reset)") from None
            except OSError as exc:
                raise LinkLost(f"the bridge's connection failed: {exc.strerror or exc}") from None
            if not data:
                raise LinkLost("the bridge closed the connection")
            self.queue += self.mav.parse_buffer(data) or []
        return self.queue.pop(0)

    def _await_reset(self, sock, end: RunEnd) -> bool:
        """Skip what the bridge sent before it acknowledged our reset; False on a stop."""
        while (m := self._next_message(sock, end)) is not None:
            if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
                if m.result != mavlink.MAV_RESULT_ACCEPTED:
                    raise LinkLost(f"the bridge refused the reset (MAV_RESULT {m.result})")
                return True
        return False

    def _collect_step(self, sock, end: RunEnd):
        """(time_us, xi, xi_dot) of the next HIL_SENSOR in the stream and the six state
        vectors of the same time, in order (never a later one); None on a stop."""
        got: dict[str, tuple] = {}
        t_us = None
        while (m := self._next_message(sock, end)) is not None:
            kind = m.get_type()
            if kind == "HIL_SENSOR":
                t_us, got = m.time_usec, {}
            elif kind == "DEBUG_VECT" and t_us is not None and m.time_usec == t_us:
                got[m.name] = (m.x, m.y, m.z)
                if all(n in got for n in STATE_VECTOR_NAMES):
                    return t_us, *state_from_vectors(got)
        return None

    def _start(self, sock) -> None:
        """Reset the plant and end the bridge's free-run in one send (see the module's docstring)."""
        n = self.mapping.n_rotors
        rest = self.mapping.controls(np.zeros(n), np.zeros(3))  # zero thrust, slack tendons
        self.outbox.send(
            sock.sendall,
            [
                self.mav.heartbeat_encode(2, 12, ARMED, 0, 4),
                self.mav.command_long_encode(
                    BRIDGE_SYSTEM_ID,
                    BRIDGE_COMPONENT_ID,
                    mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
                    0,
                    REBOOT_AUTOPILOT,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                ),
                self.mav.hil_actuator_controls_encode(0, rest, ARMED, 1),
            ],
        )

    def fly(self, duration: float | None = None, progress: bool | None = False) -> tuple[Recorder, dict]:
        """Fly the scenario for duration s (default: the scenario's); the rows flown and the
        metrics, also when the run ends early (``status``, ``reason``). Connecting raises
        (ConnectionRefusedError, TimeoutError) when there is no bridge."""
        sc = self.scenario
        duration = sc.duration if duration is None else duration
        steps = int(round(duration / self.step_s))
        # compiled code loads from disk on its first call (tens of ms): before connecting; a
        # cold cache compiles it, said first (as acms simulate does)
        compiling_notice(self.ctrl.warm_up, enabled=progress is not False, about_s=COMPILE_ESTIMATE_S["python loop"])
        sock = socket.create_connection((self.host, self.port), timeout=STATE_TIMEOUT_S)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(RECEIVE_SLICE_S)
        rec = Recorder(sc.plant.rotors.count, steps)
        bar = Progress(duration, "autopilot", enabled=progress)
        wall = time.perf_counter()
        status, reason = COMPLETED, ""
        try:
            with RunEnd(bar) as end:
                try:
                    self._fly_steps(sock, end, rec, bar, steps)
                except LinkLost as exc:
                    status, reason = STOPPED, str(exc)
            if end.status != COMPLETED:
                status, reason = end.status, end.reason
        finally:
            sock.close()
        wall = time.perf_counter() - wall
        if self.held_steps:
            log.warning(
                "the bridge stepped %d times without this autopilot's answer (its lockstep timeout): "
                "the result depends on timing; give the bridge a longer --lockstep-timeout",
                self.held_steps,
            )
        reached = float(rec.last[0]) if rec.k else 0.0
        metrics = {
            "scenario": sc.name,
            "mode": "mavlink-autopilot",
            **run_status(status, reached, reason),
            "duration_s": duration,
            "held_steps": self.held_steps,
        }
        if rec.k:
            metrics.update(
                compute_metrics(
                    rec,
                    sc.transient,
                    self.step_s,
                    sc.plant.rotors.max_thrust,
                    wall,
                    duration if status == COMPLETED else reached,
                )
            )
        return rec, metrics

    def _fly_steps(self, sock, end: RunEnd, rec: Recorder, bar: Progress, steps: int) -> None:
        """One controller update per HIL_SENSOR from the reset on, each answered (but the last)."""
        self._start(sock)
        if not self._await_reset(sock, end):
            return
        t0_us = previous_us = None
        for k in range(steps + 1):
            state = self._collect_step(sock, end)
            if state is None:
                return
            t_us, xi, xi_dot = state
            if t0_us is None:
                t0_us = t_us  # the flight starts at the first state after the reset
            elif t_us != previous_us + self.step_us:
                self.held_steps += max((t_us - previous_us) // self.step_us - 1, 0)
            previous_us = t_us
            t = (t_us - t0_us) * 1e-6
            ref = self.traj(t)
            out = self.ctrl.update(xi, xi_dot, *ref, self.step_s)  # commands, then the adaptation step
            rec.add(
                t,
                xi,
                xi_dot,
                ref[0],
                np.full(3, np.nan),
                out.thrusts,
                out.tensions,
                out.delta,
                out.thrust_saturated,
                out.tension_clipped,
            )
            bar.update(t)
            if k == steps:
                return
            controls = self.mapping.controls(out.thrusts, out.tensions)
            self.outbox.send(sock.sendall, [self.mav.hil_actuator_controls_encode(t_us, controls, ARMED, 1)])

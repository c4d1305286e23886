"""The scenario's controller as an external autopilot of PX4's simulator API: our adaptive
sliding mode controller, or ``controller.class`` (a user's controller, as ``acms simulate``
flies it).

It connects to the bridge as PX4 does (TCP client, heartbeat), reads the vehicle's state
after every HIL_SENSOR (the bridge's float32 DEBUG_VECT state vectors, which carry the
arm; HIL_STATE_QUATERNION is quantized to 1 cm and 1 cm/s) and answers each step with
HIL_ACTUATOR_CONTROLS: rotor controls through the inverse motor curve u = sqrt(T / T_max),
tendon controls 2 F / F_max - 1 on the bridge's tendon channels, armed. The helix of the paper
thus flies over MAVLink, bridge and FMU.
"""
from __future__ import annotations

import socket
import time

import numpy as np

from acms_fmu.sim.output import Progress
from acms_fmu.sim.report import Recorder, compute_metrics
from acms_fmu.sim.scenario import Scenario

from .encoding import STATE_VECTOR_NAMES, Outbox, endpoint, state_from_vectors
from .mapping import ARMED, ActuatorMapping

SYSTEM_ID, COMPONENT_ID = 1, 1  # PX4's address on the simulator link: the autopilot takes its place


class MAVLinkAutopilot:
    def __init__(self, scenario: Scenario, host: str = "127.0.0.1", port: int = 4560,
                 mapping: ActuatorMapping | None = None, step_s: float = 0.004):
        self.scenario = scenario
        self.mapping = mapping or ActuatorMapping.from_params(scenario.plant)
        self.ctrl = scenario.make_controller()  # the ASMC, or controller.class (its results checked)
        self.traj = scenario.make_trajectory()
        self.host, self.port, self.step_s = host, port, step_s
        self.mav = endpoint(SYSTEM_ID, COMPONENT_ID)
        self.outbox = Outbox(self.mav)
        self.queue: list = []

    def _collect_step(self, sock, settle: float = 0.0) -> tuple[int, np.ndarray, np.ndarray]:
        """Block until one HIL_SENSOR and the six state vectors of the same time arrived.

        With ``settle`` > 0, keep reading until the link is quiet for that long and return
        the newest complete state: sensor sets sent while the bridge free-ran before our
        first actuator message must not be answered one by one (that would leave the
        loop steps behind the vehicle for the whole flight).
        """
        got: dict[str, tuple] = {}
        t_us = None
        deadline = time.monotonic() + 10.0
        while True:
            while self.queue:
                m = self.queue.pop(0)
                kind = m.get_type()
                if kind == "HIL_SENSOR":
                    t_us = m.time_usec
                elif kind == "DEBUG_VECT":
                    got[m.name] = (m.time_usec, (m.x, m.y, m.z))
            complete = t_us is not None and all(n in got and got[n][0] == t_us for n in STATE_VECTOR_NAMES)
            if complete and settle > 0:
                sock.settimeout(settle)
                try:
                    data = sock.recv(65536)
                except socket.timeout:
                    data = None
                finally:
                    sock.settimeout(10)
                if data:
                    self.queue += self.mav.parse_buffer(data) or []
                    continue
            if complete:
                return t_us, *state_from_vectors({n: got[n][1] for n in STATE_VECTOR_NAMES})
            if time.monotonic() > deadline:
                raise TimeoutError("no state from the bridge for 10 s")
            data = sock.recv(65536)
            if not data:
                raise ConnectionError("the bridge closed the connection")
            self.queue += self.mav.parse_buffer(data) or []

    def fly(self, duration: float | None = None, progress: bool | None = False) -> tuple[Recorder, dict]:
        sc = self.scenario
        duration = sc.duration if duration is None else duration
        steps = int(round(duration / self.step_s))
        # compiled code loads from disk on its first call (tens of ms): do that before
        # connecting, or the bridge free-runs the vehicle without thrust meanwhile
        self.ctrl.warm_up()
        sock = socket.create_connection((self.host, self.port), timeout=10)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.outbox.send(sock.sendall, [self.mav.heartbeat_encode(2, 12, ARMED, 0, 4)])
        rec = Recorder(sc.plant.rotors.count, steps)
        bar = Progress(duration, "autopilot", enabled=progress)
        t0_us = None
        wall = time.perf_counter()
        try:
            for k in range(steps + 1):
                t_us, xi, xi_dot = self._collect_step(sock, settle=0.1 if k == 1 else 0.0)
                if t0_us is None:
                    t0_us = t_us  # the flight starts at the first state it sees
                t = (t_us - t0_us) * 1e-6
                ref = self.traj(t)
                out = self.ctrl.update(xi, xi_dot, *ref, self.step_s)  # commands, then the adaptation step
                rec.add(t, xi, xi_dot, ref[0], np.full(3, np.nan), out.thrusts, out.tensions, out.delta,
                        out.thrust_saturated, out.tension_clipped)
                if k == steps:
                    break
                controls = self.mapping.controls(out.thrusts, out.tensions)
                self.outbox.send(sock.sendall, [self.mav.hil_actuator_controls_encode(t_us, controls, ARMED, 1)])
                bar.update(t)
        finally:
            bar.close()
            sock.close()
        wall = time.perf_counter() - wall
        metrics = compute_metrics(rec.table(), sc.transient, self.step_s, sc.plant.rotors.max_thrust, wall, duration)
        return rec, {"scenario": sc.name, "mode": "mavlink-autopilot", **metrics}


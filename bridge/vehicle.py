"""The simulated vehicle a MAVLink link serves (``px4``, ``gcs``): the plant FMU hosted
through fmpy (``plant_host``), the actuator setpoints held between messages and saturated
by the actuator mapping, the sensors, the simulation clock, the vehicle's state in
MAVLink's frames (world NED, body FRD), and sends with per-type counters.

A link subclasses :class:`VehicleHost` and adds its transport and its messages.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from acms_fmu.model.params import ACMSParams, ParameterError

from .encoding import Outbox, endpoint
from .frames import enu_to_ned, flu_to_frd, quat_enu_flu_to_ned_frd
from .mapping import ActuatorMapping
from .plant_host import FMUPlant, bridge_plant_parameters
from .sensors import SensorParams, SensorSuite


#: A link's pace: simulated seconds per wall-clock second, 0 for as fast as possible, else
#: in [SPEED_MIN, SPEED_MAX] (a smaller pace waits longer per step than a peer's patience)
SPEED_MIN, SPEED_MAX = 0.01, 100.0
AS_FAST_AS_POSSIBLE = 0.0


def check_speed(option: str, value: float) -> None:
    """Refuse a pace that is not 0 (as fast as possible) or in [SPEED_MIN, SPEED_MAX]."""
    if not (value == AS_FAST_AS_POSSIBLE or (math.isfinite(value) and SPEED_MIN <= value <= SPEED_MAX)):
        raise ParameterError(
            f"{option} {value!r} is invalid: must be 0 (as fast as possible) or in "
            f"[{SPEED_MIN:g}, {SPEED_MAX:g}] (times wall-clock time)"
        )


@dataclass
class HostStats:
    """What a link counted; each link's stats add their own counters."""

    steps: int = 0
    bad_data: int = 0
    unknown_messages: int = 0
    refused_steps: int = 0  # steps the plant refused or that it was held for
    handler_errors: int = 0  # messages whose handling raised (a bug: logged, the link goes on)
    sent: dict = field(default_factory=dict)  # messages sent, by type


class VehicleHost:
    """The plant FMU as a vehicle stepped by a fixed step, with held thrusts and tensions.

    ``time_us`` is the link's clock in microseconds; it advances one step per
    :meth:`advance`, also while the plant is held after a refused step.
    """

    log = logging.getLogger("acms.bridge")  # each link names its own

    def __init__(
        self,
        fmu: Path,
        step_s: float,
        stats: HostStats,
        system: int,
        component: int,
        params: ACMSParams | None = None,
        sensors: SensorParams | None = None,
        mapping: ActuatorMapping | None = None,
        ground: bool = True,
        initial_xi=None,
        wind=None,
    ):
        """step_s: the simulation step (s); system, component: the link's MAVLink address;
        sensors None: :class:`SensorParams`' defaults (no noise); ground: the ground plane
        on; initial_xi: the plant's initial generalized coordinates (default: at rest on
        the gear, or at the origin without ground); wind: ``WindSettings`` (None: still air)."""
        self.params = params or ACMSParams()
        self.mapping = mapping or ActuatorMapping.from_params(self.params)
        self.sensor_params = sensors or SensorParams()
        self.step_us = int(round(step_s * 1e6))
        self.plant = FMUPlant(
            Path(fmu), step_s, bridge_plant_parameters(self.params, ground, initial_xi), self.params.rotors.count, wind
        )
        self.stats = stats
        self.mav = endpoint(system, component)
        self.outbox = Outbox(self.mav, stats.sent)
        self.sensors = SensorSuite(self.sensor_params)
        self.time_us = 0
        self.actuators_off()

    # --- actuators --------------------------------------------------------------------
    def actuators_off(self) -> None:
        """Zero thrust and slack tendons."""
        self.thrusts = np.zeros(self.mapping.n_rotors)
        self.tensions = np.zeros(3)

    def apply_controls(self, controls, mode: int, tendons: bool = True) -> None:
        """Hold the thrusts (and, with tendons, the tensions) that 16 normalized actuator
        controls give (HIL_ACTUATOR_CONTROLS; all zero unless mode says armed)."""
        thrusts, tensions = self.mapping.apply(controls, mode)
        self.thrusts = thrusts
        if tendons:
            self.tensions = tensions

    def apply_tendon_controls(self, controls) -> None:
        """Hold the tensions of tendon controls in [-1, 1] (clipped); NaN leaves a tendon
        as it is."""
        for i, v in enumerate(controls):
            if math.isfinite(v):
                self.tensions[i] = self.mapping.tension_for_control(v)

    # --- the simulation ---------------------------------------------------------------
    def advance(self) -> None:
        """One simulation step with the held inputs (the clock advances also while the
        plant is held)."""
        if not self.plant.step(self.thrusts, self.tensions):
            self.stats.refused_steps += 1
        self.time_us += self.step_us
        self.stats.steps += 1

    def gps_fix(self) -> dict:
        """A GPS fix of the vehicle now, with the GPS noise (:meth:`SensorSuite.gps`)."""
        return self.sensors.gps(self.plant.position, self.plant.velocity)

    # --- the vehicle in MAVLink's frames ----------------------------------------------
    @property
    def quaternion_ned_frd(self) -> np.ndarray:
        return quat_enu_flu_to_ned_frd(self.plant.quaternion)

    @property
    def body_rate_frd(self) -> np.ndarray:
        """rad/s."""
        return flu_to_frd(self.plant.body_rate)

    @property
    def velocity_ned(self) -> np.ndarray:
        """m/s."""
        return enu_to_ned(self.plant.velocity)

    # --- messages ---------------------------------------------------------------------
    def is_bad_data(self, msg) -> bool:
        """True, and counted, for bytes received that are no valid message."""
        if msg.get_type() == "BAD_DATA":
            self.stats.bad_data += 1
            return True
        return False

    def guarded(self, kind: str, handle, failed=None):
        """handle(); if it raises (a bug of ours), the error is logged and counted and
        failed returned: no message ends the link."""
        try:
            return handle()
        except Exception:
            self.stats.handler_errors += 1
            self.log.exception("%s not handled", kind)
            return failed

    def close(self) -> None:
        self.plant.close()

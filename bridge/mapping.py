"""From PX4's normalized actuator outputs (HIL_ACTUATOR_CONTROLS) to plant inputs.

What a channel carries is set by PX4's output function of that output
(``PWM_MAIN_FUNCn`` in SITL); PX4's pwm_out_sim scales motors to [0, 1] and every other
function to [-1, 1] (``src/modules/simulation/pwm_out_sim/PWMSim.cpp``).

- Channels 0 .. n-1 (Motor1..n) drive the rotors through the motor curve T = T_max u^2,
  u in [0, 1]. PX4 allocates thrust linearly and inverts this curve when the airframe
  sets ``THR_MDL_FAC 1`` (``src/lib/mixer_module/functions/FunctionMotors.hpp``), so PX4's
  normalized thrust command c arrives as u = sqrt(c) and the rotor gives T_max c.
- Three configurable channels (Offboard Actuator Set 1-3, which MAV_CMD_DO_SET_ACTUATOR
  drives) pull the tendons over PX4's full servo range: F = F_max (u + 1) / 2, so
  u = -1 is a slack tendon, 0 half tension (three equal tensions do not bend the arm) and
  +1 the maximum.

Everything is zero while the vehicle is disarmed (mode without bit 128); a NaN control
counts as 0 and an out-of-range one as its nearest valid value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from acms_fmu.model.params import ACMSParams, RotorParams, TendonParams

ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED
N_CONTROLS = 16  # HIL_ACTUATOR_CONTROLS.controls


@dataclass(frozen=True)
class ActuatorMapping:
    n_rotors: int = 8
    max_thrust: float = RotorParams.max_thrust  # N at u = 1
    max_tension: float = TendonParams.max_tension  # N at u = +1
    tendon_channels: tuple[int, int, int] = (8, 9, 10)

    def __post_init__(self):
        used = list(range(self.n_rotors)) + list(self.tendon_channels)
        if len(set(used)) != len(used) or max(used) >= N_CONTROLS or min(used) < 0:
            raise ValueError(
                f"bridge mapping: tendon channels {self.tendon_channels} must be distinct, "
                f"in 0..{N_CONTROLS - 1} and not among the rotor channels 0..{self.n_rotors - 1}"
            )

    @classmethod
    def from_params(cls, params: ACMSParams, tendon_channels: tuple[int, int, int] | None = None) -> "ActuatorMapping":
        """The mapping of a vehicle with these parameters (rotor count, T_max, F_max)."""
        channels = {} if tendon_channels is None else {"tendon_channels": tuple(tendon_channels)}
        return cls(params.rotors.count, params.rotors.max_thrust, params.tendons.max_tension, **channels)

    def apply(self, controls, mode: int) -> tuple[np.ndarray, np.ndarray]:
        """(thrusts (n,), tensions (3,)) in N for 16 controls and the message's mode."""
        if not mode & ARMED:
            return np.zeros(self.n_rotors), np.zeros(3)
        # plain floats, not numpy: this runs once per lockstep step on 16 values
        u = [float(c) if math.isfinite(c) else 0.0 for c in controls[:N_CONTROLS]]
        u += [0.0] * (N_CONTROLS - len(u))
        thrusts = np.array([self.max_thrust * min(max(c, 0.0), 1.0) ** 2 for c in u[: self.n_rotors]])
        tensions = np.array([self.tension_for_control(u[c]) for c in self.tendon_channels])
        return thrusts, tensions

    def tension_for_control(self, control: float) -> float:
        """The tension in N for a tendon control in [-1, 1] (clipped): F_max (u + 1) / 2."""
        return self.max_tension * (min(max(control, -1.0), 1.0) + 1.0) / 2.0

    def control_for_thrust(self, thrust: float) -> float:
        """The motor control in [0, 1] giving this thrust in N (inverse motor curve)."""
        return math.sqrt(min(max(thrust / self.max_thrust, 0.0), 1.0))

    def control_for_tension(self, tension: float) -> float:
        """The tendon control in [-1, 1] giving this tension in N."""
        return 2.0 * min(max(tension / self.max_tension, 0.0), 1.0) - 1.0

    def controls(self, thrusts, tensions) -> list[float]:
        """The 16 controls of HIL_ACTUATOR_CONTROLS giving these thrusts and tensions (N):
        the inverse of :meth:`apply` for an armed vehicle, other channels 0."""
        u = np.zeros(N_CONTROLS)
        u[: self.n_rotors] = [self.control_for_thrust(T) for T in thrusts]
        u[list(self.tendon_channels)] = [self.control_for_tension(F) for F in tensions]
        return u.tolist()

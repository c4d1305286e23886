"""From PX4's normalized actuator controls to plant inputs.

Channels 0 .. n-1 drive the rotors through a motor curve T = T_max u^2 (u in [0, 1], the
thrust model PX4's CA_ROTORn_CT describes); three configurable channels drive the tendons,
F = F_max u. Everything is zero while the vehicle is disarmed (HIL_ACTUATOR_CONTROLS.mode
without bit 128), and a NaN or out-of-range control counts as its nearest valid value
(NaN as 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED


@dataclass(frozen=True)
class ActuatorMapping:
    n_rotors: int = 8
    max_thrust: float = 15.0  # N at u = 1
    max_tension: float = 50.0  # N at u = 1
    tendon_channels: tuple[int, int, int] = (8, 9, 10)

    def __post_init__(self):
        used = list(range(self.n_rotors)) + list(self.tendon_channels)
        if len(set(used)) != len(used) or max(used) > 15 or min(used) < 0:
            raise ValueError(f"bridge mapping: tendon channels {self.tendon_channels} must be distinct, "
                             f"in 0..15 and not among the rotor channels 0..{self.n_rotors - 1}")

    def apply(self, controls, mode: int) -> tuple[np.ndarray, np.ndarray]:
        """(thrusts (n,), tensions (3,)) in N for 16 controls and the message's mode."""
        if not mode & ARMED:
            return np.zeros(self.n_rotors), np.zeros(3)
        u = np.array([0.0 if not math.isfinite(c) else c for c in controls[:16]], dtype=float)
        u = np.clip(np.pad(u, (0, 16 - u.size)), 0.0, 1.0)
        thrusts = self.max_thrust * u[: self.n_rotors] ** 2
        tensions = self.max_tension * u[list(self.tendon_channels)]
        return thrusts, tensions

    def control_for_thrust(self, thrust: float) -> float:
        """The normalized control giving this thrust (inverse motor curve)."""
        return math.sqrt(min(max(thrust / self.max_thrust, 0.0), 1.0))

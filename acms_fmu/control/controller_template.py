"""A controller of your own: copy this file, rename the class, write your control law.

    cp "$(python -c 'import acms_fmu.control.controller_template as m; print(m.__file__)')" my_controller.py
    acms simulate helix --controller my_controller:MyController

As it stands it only cancels gravity and the arm's elasticity (u = G(xi), eq. 24 at
rest): started at rest, the vehicle holds where it is. Replace the ``u = ...`` line with
your law. The contract (units, what ``update`` returns, which fields are optional) is in
:mod:`acms_fmu.control.interfaces`. The same class becomes an FMU with
``acms build-controller-fmu my_controller:MyController --out my.fmu``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acms_fmu.control.allocation import RotorAllocator, TendonAllocator, body_wrench_from_generalized
from acms_fmu.model.dynamics import ACMSModel
from acms_fmu.model.kinematics import angles_from_bending
from acms_fmu.model.params import ACMSParams


@dataclass
class Commands:
    thrusts: np.ndarray  # N, one per rotor
    tensions: np.ndarray  # N, one per tendon
    thrust_saturated: bool = False  # optional: recorded in timeseries.csv and the metrics
    tension_clipped: bool = False  # optional


class MyController:
    """Built once per run from the controller's model of the vehicle (the plant's
    parameters scaled by the scenario's [uncertainty]) and the keyword arguments of the
    scenario's [controller.options]."""

    def __init__(self, nominal: ACMSParams, tendon_rule: str = "force-sector"):
        self.model = ACMSModel(nominal)  # B(xi): mass_matrix, C: coriolis_matrix, G: gravity_vector
        self.rotors = RotorAllocator(nominal)  # body wrench [F; tau] -> bounded thrusts
        self.tendons = TendonAllocator(nominal, tendon_rule)  # arm generalized force -> tensions >= 0

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt: float) -> Commands:
        """Commands held over the next dt (s), for the state and the reference at this step."""
        u = self.model.gravity_vector(xi)  # generalized force (8,): N on x y z, N m on the angles and the arm
        rotors = self.rotors.solve(body_wrench_from_generalized(xi, u))
        q2 = angles_from_bending(xi[6], xi[7])[1]  # bending direction (rad): it picks the tendon pair (table2 rule)
        tendons = self.tendons.solve(u[6:8], q2)
        return Commands(rotors.thrusts, tendons.tensions, not rotors.feasible, tendons.clipped)

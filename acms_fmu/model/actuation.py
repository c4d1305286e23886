"""Actuation model: tilted rotors (eq. 30 corrected), tendons (eqs. 31-35), and the
generalized forces they produce (eqs. 27-29 with u_att = Q^T tau)."""

from __future__ import annotations

import math

import numpy as np

from ..validation import finite_vector as _finite, sized_vector as _sized
from .dynamics import model_constants
from .rotor_geometry import allocation_matrix
from .kernels.forces import (
    INPUT_BLOCK,
    INPUT_U,
    MAX_EXTERNAL_LOAD,
    MAX_WIND_SPEED,
    input_block_names,
    input_forces,
    pack_inputs,
)
from .kinematics import arm_section, euler_rate_matrix, rotation_matrix
from .params import ACMSParams, TendonParams


def tendon_matrix(tendons: TendonParams) -> np.ndarray:
    """D_ten (2 x 3): u_arm = D_ten F_ten in the (ux, uy) chart.

    Tendon i at beta_i shortens by r (ux cos beta_i + uy sin beta_i) (eqs. 31-33), so its
    column is r [cos beta_i, sin beta_i], constant in this chart.
    """
    b = np.radians(np.asarray(tendons.angles_deg, dtype=float))
    return tendons.offset * np.vstack([np.cos(b), np.sin(b)])


def tip_jacobian(params: ACMSParams, xi) -> np.ndarray:
    """World velocity of the arm tip per xi_dot (3 x 8): [I, -skew(R p) T_q, R J_p]."""
    xi = np.asarray(xi, dtype=float)
    arm = params.arm
    p, _, jp, _ = arm_section(xi[6], xi[7], 1.0, arm.length, arm.base_offset)
    R = rotation_matrix(*xi[3:6])
    T = R @ euler_rate_matrix(xi[3], xi[4])
    rp = R @ p
    skew = np.array([[0.0, -rp[2], rp[1]], [rp[2], 0.0, -rp[0]], [-rp[1], rp[0], 0.0]])
    return np.hstack([np.eye(3), -skew @ T, R @ jp])


class Actuation:
    """Maps actuator commands and external loads to generalized forces.

    The mapping itself is the compiled ``kernels.forces.input_forces`` (the plant's integrator
    calls it at every stage, so that body-fixed thrusts turn with the UAV within a
    step); this class packs the held input vector and evaluates it at a state.
    """

    def __init__(self, params: ACMSParams | None = None):
        self.params = params if params is not None else ACMSParams()
        self.A = allocation_matrix(self.params.rotors)
        self.D_ten = tendon_matrix(self.params.tendons)
        self._model = model_constants(self.params)  # the packing and input_forces read the rotors and the arm
        self._idle = self._pack(np.zeros(self.n_rotors + 15))  # no input given

    @property
    def n_rotors(self) -> int:
        return self.params.rotors.count

    def body_wrench(self, thrusts) -> np.ndarray:
        """[F; tau] in F_q (N, N m) for rotor thrusts T (N)."""
        return self.A @ np.asarray(thrusts, dtype=float)

    def input_vector(
        self, u=None, *, thrusts=None, tensions=None, force=None, torque=None, tip_force=None, wind=None
    ) -> np.ndarray:
        """Held inputs in the layout of ``kernels.forces.input_forces``, packed by the one
        packing every caller uses (``kernels.forces.pack_inputs``).

        u: generalized forces (8,); thrusts: rotor thrusts (N, n; limited to the rotors' speed
        range); tensions: tendon tensions (N, 3); force, torque: on the UAV in the world frame
        (N, N m); tip_force: at the arm tip in the world frame (N); wind: the air's velocity
        (m/s, world). Omitted ones are zero.
        Raises ValueError for a wrong size, a non-finite value, a negative thrust or tension,
        or a load or wind beyond ``MAX_EXTERNAL_LOAD`` / ``MAX_WIND_SPEED``, naming the input.
        """
        given = (thrusts, tensions, force, torque, tip_force, wind)
        if all(v is None for v in given):  # the packing of an all-zero block, made once
            inp = self._idle.copy()
        else:
            block = np.zeros(self.n_rotors + 15)
            start = 0
            for (_, size), keyword, value in zip(INPUT_BLOCK, _KEYWORDS, given):
                size = size or self.n_rotors
                if value is not None:
                    block[start : start + size] = _sized(keyword, value, size)  # pack_inputs checks the values
                start += size
            inp = self._pack(block)
        if u is not None:
            inp[INPUT_U : INPUT_U + 8] += _finite("u", u, 8)
        return inp

    def _pack(self, block) -> np.ndarray:
        """``pack_inputs`` of an input block, its refusal a ValueError naming the input."""
        inp, bad = pack_inputs(block, self.D_ten, math.inf, math.inf, self._model)
        if bad:
            name = input_block_names(self.n_rotors)[bad - 1]
            raise ValueError(
                f"input {name} = {block[bad - 1]!r} is invalid: must be finite, thrusts and tensions "
                f">= 0, loads within +-{MAX_EXTERNAL_LOAD:g} (N, N m), the wind within "
                f"+-{MAX_WIND_SPEED:g} m/s"
            )
        return inp

    def forces(self, xi, inp) -> np.ndarray:
        """Generalized forces (8,) of the held inputs at the state xi."""
        return input_forces(np.ascontiguousarray(xi, dtype=np.float64), inp, self._model)

    def generalized_forces(self, xi, thrusts, tensions) -> np.ndarray:
        """u (8,) from rotor thrusts (n,) and tendon tensions (3,): eqs. 27-29.

        u_pos = R_q F, u_att = Q^T tau (virtual work tau . omega^q = tau . Q phi_dot;
        the paper's Q^-1 is wrong off level), u_arm = D_ten F_ten.
        """
        return self.forces(xi, self.input_vector(thrusts=thrusts, tensions=tensions))

    def external_forces(self, xi, force=(0, 0, 0), torque=(0, 0, 0), tip_force=(0, 0, 0)) -> np.ndarray:
        """u (8,) of a world force (N) and torque (N m) on the UAV and a world force at the tip."""
        return self.forces(xi, self.input_vector(force=force, torque=torque, tip_force=tip_force))


#: input_vector's keywords of the INPUT_BLOCK entries
_KEYWORDS = ("thrusts", "tensions", "force", "torque", "tip_force", "wind")

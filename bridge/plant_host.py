"""The plant FMU hosted through fmpy, as the bridge flies it: the very FMU users ship.

A thin wrapper over the co-simulation master with one component and no connections:
set thrusts and tensions (and the wind of step k, from a ``WindField``), step, read the
outputs the sensors need.

A step the plant refuses (or one whose outputs are not finite) does not end a bridge: it
is logged once with the plant's reason, and the vehicle is held at its last accepted state
(``refusal`` says why) until :meth:`FMUPlant.reset`. What a link sends for a held vehicle is
the link's: the PX4 link stops the sensors (``bridge.px4``), the ground-station link reports
an emergency with unhealthy sensors (``bridge.gcs``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from acms_fmu.cosim.master import Master
from acms_fmu.cosim.ports import CosimError
from acms_fmu.cosim.system import System, plant_parameter_values

log = logging.getLogger("acms.bridge.plant")

OUTPUTS = (
    ["position[1]", "position[2]", "position[3]", "velocity[1]", "velocity[2]", "velocity[3]"]
    + [f"quaternion[{i}]" for i in range(1, 5)]
    + [f"body_rate[{i}]" for i in (1, 2, 3)]
    + [f"imu.specific_force[{i}]" for i in (1, 2, 3)]
    + [f"xi[{i}]" for i in range(1, 9)]
    + ["arm.q1", "arm.q2"]
    + [f"arm.tip_position[{i}]" for i in (1, 2, 3)]
    + [f"xi_dot[{i}]" for i in range(1, 9)]
)


class FMUPlant:
    """The ACMSPlant FMU with held actuator inputs, stepped by a fixed step."""

    def __init__(self, fmu: Path, step: float, parameters: dict | None = None, n_rotors: int = 8, wind=None):
        """wind: a :class:`~acms_fmu.model.wind.WindSettings` held over each step (None: still air)."""
        from acms_fmu.model.wind import WindField

        self.fmu, self.step_size, self.n_rotors = Path(fmu), float(step), n_rotors
        self.wind = WindField(wind, self.step_size)
        self.parameters = dict(parameters or {})
        system = System({"plant": self.fmu}, [], {"plant": self.parameters}, 0.0, 1e9, "bridge")
        self.master = Master(system, self.step_size)
        self._ports()

    def _ports(self) -> None:
        names = (
            [f"thrust[{i}]" for i in range(1, self.n_rotors + 1)]
            + [f"tension[{i}]" for i in (1, 2, 3)]
            + [f"wind[{i}]" for i in (1, 2, 3)]
        )
        self.steps = 0  # steps taken since the start: the wind's step
        self._inputs = self.master.port("plant", names)
        self._outputs = self.master.port("plant", OUTPUTS)
        self.refusal: str | None = None  # why the plant is held, None while it steps
        self.read()

    def reset(self) -> None:
        """The plant at its initial state, in new instances of the FMU extracted once."""
        self.master.reset()
        self._ports()

    @property
    def time(self) -> float:
        return self.master.time

    def step(self, thrusts, tensions) -> bool:
        """One step with these thrusts and tensions (N); False, and nothing changes, when
        the plant refuses it or has refused one since the last reset."""
        if self.refusal is not None:
            return False
        try:
            self._inputs.set(list(thrusts) + list(tensions) + list(self.wind.at(self.steps)))
            self.master.do_step()
            self.steps += 1
            self.read()
        except CosimError as exc:
            self.refusal = str(exc)
            log.error("the plant refused a step: held at t = %.3f s until a reset\n%s", self.time, exc)
            return False
        return True

    def read(self) -> None:
        o = self._outputs.array()
        if not np.isfinite(o).all():  # keeps the last finite outputs
            raise CosimError(
                f"plant: outputs not finite at t = {self.time:g} s: "
                + ", ".join(n for n, v in zip(OUTPUTS, o) if not np.isfinite(v))
            )
        self.position, self.velocity = o[0:3], o[3:6]
        self.quaternion, self.body_rate, self.specific_force = o[6:10], o[10:13], o[13:16]
        self.xi = o[16:24]
        self.q1, self.q2, self.tip = o[24], o[25], o[26:29]
        self.xi_dot = o[29:37]

    def close(self) -> None:
        self.master.close()


def bridge_plant_parameters(params, ground: bool, initial_xi=None) -> dict:
    """Plant FMU parameters for a bridge: the physical parameters of ``params`` (the arm's
    modes and routing too), ground on or off, resting on the gear unless an initial state
    is given (the plant takes the ground's short internal steps near it)."""
    out = plant_parameter_values(params)
    out["environment.ground"] = bool(ground)
    if initial_xi is not None:
        # the pose and mode 0 (a modal plant FMU starts its higher modes straight)
        out.update({f"initial.xi[{i + 1}]": float(v) for i, v in enumerate(initial_xi[:8])})
    elif ground:
        out["initial.xi[3]"] = params.environment.ground_height + params.uav.gear_height
    return out

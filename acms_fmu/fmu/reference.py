"""ACMSReference: the registered trajectories (hover, helix, infinity, ...:
:mod:`acms_fmu.control.trajectories`) as an FMI 2.0 co-simulation slave; outputs xi_d,
xi_d_dot, xi_d_ddot at the slave's current time. ``kind`` selects the trajectory by its
code; each trajectory's fields are parameters ``<kind>.<field>``."""

from __future__ import annotations

import dataclasses

from ..control.trajectories import TRAJECTORIES, by_code
from ..model.kernels.linalg import all_finite
from ..model.params import ParameterError
from .base import VectorSlave
from .variables import reference_variables


class ACMSReference(VectorSlave):
    description = "Reference trajectories of the ACMS (paper sec. 6): " + ", ".join(TRAJECTORIES)
    stop_time = 30.0  # the helix

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        table = reference_variables()
        refs = {v.name: self.register(v) for v in table}
        self.vr_kind = refs["kind"]
        # per trajectory class: {field: value reference or slice}
        self.fields = {
            cls: {f.name: refs[f"{kind}.{f.name}"] for f in dataclasses.fields(cls)}
            for kind, cls in TRAJECTORIES.items()
        }
        self.outputs = slice(refs["xi_d"].start, refs["xi_d_ddot"].stop)
        self.check_registered(table)
        self.traj = TRAJECTORIES["helix"]()
        self._publish(0.0)

    def trajectory(self):
        cls = by_code(int(self.r[self.vr_kind]))
        v = self.r.tolist()
        return cls(
            **{name: tuple(v[ref]) if isinstance(ref, slice) else v[ref] for name, ref in self.fields[cls].items()}
        )

    def initialize(self) -> None:
        self.traj = self.trajectory()
        problem = self._publish(self.time)
        if problem:
            raise ParameterError(problem)

    def _publish(self, t: float) -> str | None:
        """The outputs at t (s); None, or why they cannot be (outputs then unchanged)."""
        table = self.traj.table(t).reshape(-1)
        if not all_finite(table):
            return (
                f"the reference at t = {t!r} s is not finite (a parameter too large or a period too short "
                f"for this time)"
            )
        self.r[self.outputs] = table
        return None

    def step(self, t: float, dt: float) -> str | None:
        return self._publish(t + dt)

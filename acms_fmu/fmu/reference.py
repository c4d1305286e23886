"""ACMSReference: the scenario trajectories (hover, helix, infinity) as an FMI 2.0
co-simulation slave; outputs xi_d, xi_d_dot, xi_d_ddot at the slave's current time."""
from __future__ import annotations

from ..model.kernels import all_finite
from ..model.params import ParameterError
from ..control.trajectories import Helix, Hover, Infinity
from .base import VectorSlave
from .controller import XI_DDOT_UNITS
from .plant import XI_DOT_UNITS, XI_NAMES, XI_UNITS


class ACMSReference(VectorSlave):
    description = "Reference trajectories of the ACMS (paper sec. 6): hover, helix, infinity"
    stop_time = 30.0  # the helix

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.vr_kind = self.integer("kind", 1, description="0 = hover, 1 = helix, 2 = infinity")
        h, hx, inf = Hover(), Helix(), Infinity()
        par = lambda name, v, unit, desc: self.real(name, v, "parameter", "fixed", unit, desc)
        self.vr_hover_pos = self.reals("hover.position", list(h.position), "parameter", "fixed", "m", "hover position")
        self.vr_hover_q = [par("hover.q1", h.q1, "rad", "arm bending"), par("hover.q2", h.q2, "rad", "arm direction")]
        self.vr_helix = [par("helix.radius", hx.radius, "m", "helix radius"),
                         par("helix.period", hx.period, "s", "time per turn"),
                         par("helix.climb_rate", hx.climb_rate, "m/s", "climb rate"),
                         par("helix.q1", hx.q1, "rad", "arm bending"), par("helix.q2", hx.q2, "rad", "arm direction")]
        self.vr_inf = [par("infinity.amplitude", inf.amplitude, "m", "figure-eight amplitude"),
                       par("infinity.height", inf.height, "m", "altitude"),
                       par("infinity.rate", inf.rate, "rad/s", "rate of the x term (y at twice it)"),
                       par("infinity.q1", inf.q1, "rad", "arm bending"),
                       par("infinity.arm_period", inf.arm_period, "s", "time per revolution of q2")]
        mk = lambda name, units, desc: self.reals(name, [0.0] * 8, "output", units=units,
                                                  descriptions=[f"{desc} {n}" for n in XI_NAMES])
        self.vr_xi = mk("xi_d", XI_UNITS, "reference")
        self.vr_xi_d_dot = mk("xi_d_dot", XI_DOT_UNITS, "reference rate of")
        self.vr_xi_d_ddot = mk("xi_d_ddot", XI_DDOT_UNITS, "reference acceleration of")
        self.outputs = slice(self.vr_xi.start, self.vr_xi_d_ddot.stop)
        self.traj = Helix()
        self._publish(0.0)

    def trajectory(self):
        kind = int(self.r[self.vr_kind])
        v = self.r.tolist()
        if kind == 0:
            return Hover(tuple(v[self.vr_hover_pos]), *(v[i] for i in self.vr_hover_q))
        if kind == 1:
            return Helix(*(v[i] for i in self.vr_helix))
        if kind == 2:
            return Infinity(*(v[i] for i in self.vr_inf))
        raise ParameterError(f"kind = {kind} is invalid: must be 0 (hover), 1 (helix) or 2 (infinity)")

    def initialize(self) -> None:
        self.traj = self.trajectory()
        problem = self._publish(self.time)
        if problem:
            raise ParameterError(problem)

    def _publish(self, t: float) -> str | None:
        """The outputs at t (s); None, or why they cannot be (outputs then unchanged)."""
        table = self.traj.table(t).reshape(-1)
        if not all_finite(table):
            return (f"the reference at t = {t!r} s is not finite (a parameter too large or a period too short "
                    f"for this time)")
        self.r[self.outputs] = table
        return None

    def step(self, t: float, dt: float) -> str | None:
        return self._publish(t + dt)

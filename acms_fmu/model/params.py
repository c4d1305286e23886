"""Physical parameters of the ACMS as typed, validated dataclasses.

Every default cites its source in a comment (docs/options.md, "Parameters",
lists them). Every value can be overridden from a TOML file::

    [uav]
    mass = 3.5
    [arm]
    length = 0.6

Validation happens at construction: a refused value raises :class:`~acms_fmu.validation.ParameterError`
whose message names the parameter (``section.name``), its value and the rule.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..validation import ParameterError, is_integer, is_number
from . import toml_format


def doc(unit: str, description: str, structural: bool = False) -> dict[str, Any]:
    """A parameter field's metadata: its unit ("" for counts and switches, "1" for
    ratios), a one-line description, and whether it is structural (fixed when an FMU is
    built: it sizes the FMU's variables). The FMU variable table reads these."""
    return {"unit": unit, "description": description, "structural": structural}


def _check(section: str, name: str, value: Any, ok: bool, rule: str) -> None:
    if not ok:
        raise ParameterError(f"{section}.{name} = {value!r} is invalid: must be {rule}")


def _finite(x: Any) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _positive(section: str, obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        _check(section, n, v, _finite(v) and float(v) > 0.0, "a finite number > 0")


def _non_negative(section: str, obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        _check(section, n, v, _finite(v) and float(v) >= 0.0, "a finite number >= 0")


def _integer(section: str, name: str, v: Any, minimum: int, maximum: int) -> None:
    """An integer count in [minimum, maximum]: every count here sizes memory or work per step."""
    ok = is_integer(v) and minimum <= v <= maximum
    _check(section, name, v, ok, f"an integer in {minimum}..{maximum}")


#: The largest counts (each sizes memory or work per step; a count of 10^5 rotors or 2^31
#: disks ran out of memory or never ended). Rotors: one HIL_ACTUATOR_CONTROLS carries 16
#: outputs, and PX4's control allocation takes at most 12 rotors (CA_ROTOR_COUNT).
MAX_ROTORS = 12
#: disks: one every 5 mm of the default 0.5 m arm, far more than any built arm carries
MAX_DISKS = 100
#: Gauss-Legendre nodes: 8 already integrate B to 1e-11 up to theta = pi; numpy's
#: leggauss stays accurate to about 100
MAX_QUADRATURE_NODES = 64

#: m, the farthest initial position: the world frame is flat around its origin (the bridge's
#: geodetic conversion, the plots' axes); 1e308 m overflowed the figures
MAX_INITIAL_DISTANCE_M = 1e6
#: m/s and rad/s, the fastest initial rate of any coordinate: far beyond what the vehicle
#: flies (an initial velocity of 1e300 m/s ran, with an infinite energy)
MAX_INITIAL_RATE = 1e4

#: relative tolerance of the inertia triangle inequality (a flat body meets it with equality)
INERTIA_RTOL = 1e-12


@dataclass(frozen=True)
class UAVParams:
    """Rigid multirotor body (without the arm)."""

    # paper sec. 6: octarotor 3.2 kg [45] carrying three 91 g Dynamixel MX-28 servos
    mass: float = field(default=3.2 + 3 * 0.091, metadata=doc("kg", "UAV mass without the arm"))  # kg
    # kg m^2, body principal axes: a first-principles estimate of the paper's 3.473 kg
    # octarotor (docs/model.md sec. 8 lists the parts): 8 rotor units (motor, 10" prop,
    # ESC) of 0.11 kg at rotors.radius 0.35 m give Izz 0.108 and Ixx = Iyy 0.054; 8 arm
    # tubes of 30 g, a 0.75 kg battery 40 mm above and the servos below the centre of mass
    # and a 1.33 kg hub add the rest. Izz = 0.93 (Ixx + Iyy): nearly flat. RotorS' neo11
    # (0.06, 0.065, 0.13), used before, breaks the triangle inequality (0.13 > 0.125).
    inertia: tuple[float, float, float] = field(
        default=(0.069, 0.070, 0.13), metadata=doc("kg.m2", "UAV principal inertia")
    )
    # landing gear: four feet at this depth below the centre of mass, on the diagonals at
    # gear_radius from the z axis; 0.6 m clears the 0.5 m arm hanging straight
    gear_height: float = field(default=0.6, metadata=doc("m", "landing-gear feet below the centre of mass"))  # m
    gear_radius: float = field(default=0.3, metadata=doc("m", "feet distance from the z axis"))  # m
    # m^2, the body's frontal area seen along its x, y, z axes for the quadratic body drag
    # F = -rho/2 |v_a| diag(C_d A) v_a (body frame, v_a the airspeed; rotorpy's parasitic drag,
    # docs/model.md "Aerodynamics"). 0: no body drag (the paper's vacuum). For this octarotor
    # about (0.04, 0.04, 0.12): the hub, battery and arms side-on, and the frame from above.
    frontal_area: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0), metadata=doc("m2", "frontal area along body x, y, z for body drag (0: none)")
    )
    # 1, a bluff body's drag coefficient (a cube face-on 1.05, Hoerner, Fluid-Dynamic Drag, 1965, ch. 3)
    drag_coefficient: float = field(default=1.05, metadata=doc("1", "body drag coefficient C_d"))

    def __post_init__(self) -> None:
        _positive("uav", self, "mass", "gear_height", "gear_radius")
        _non_negative("uav", self, "drag_coefficient")
        a = self.frontal_area
        _check(
            "uav",
            "frontal_area",
            a,
            len(a) == 3 and all(_finite(v) and v >= 0 for v in a),
            "three finite numbers >= 0 (m^2 along body x, y, z)",
        )
        i = self.inertia
        ok = len(i) == 3 and all(_finite(v) and v > 0 for v in i)
        _check("uav", "inertia", i, ok, "three finite numbers > 0 (Ixx, Iyy, Izz)")
        # a rigid body's principal moments obey the triangle inequality (Izz = sum of
        # m (x^2 + y^2) <= Ixx + Iyy, and so on); equality is a flat body, allowed to
        # INERTIA_RTOL. A physics engine (MuJoCo) refuses a body that breaks it.
        axes = ("Ixx", "Iyy", "Izz")
        for k in range(3):
            rest = sum(i) - i[k]
            others = " + ".join(a for j, a in enumerate(axes) if j != k)
            _check(
                "uav",
                "inertia",
                i,
                i[k] <= rest * (1.0 + INERTIA_RTOL),
                f"physical: each principal moment <= the sum of the other two (triangle inequality), "
                f"but {axes[k]} = {i[k]:g} > {others} = {rest:g}",
            )


@dataclass(frozen=True)
class RotorParams:
    """Tilted-rotor layout of eq. 30 (rotor i at angle i*2pi/n, rotor n on +X_q)."""

    # paper sec. 6: octarotor
    count: int = field(
        default=8,
        metadata=doc("", "number of rotors (structural: fixes the number of thrust variables)", structural=True),
    )
    # m, d: propeller clearance for 10" props on 8 arms
    radius: float = field(default=0.35, metadata=doc("m", "rotor distance d from the centre"))
    cant_deg: float = field(default=25.0, metadata=doc("deg", "rotor cant angle"))  # deg, paper sec. 6
    # m, k: RotorS moment constant for 10" props
    torque_ratio: float = field(default=0.016, metadata=doc("m", "rotor torque/thrust ratio k"))
    # N per rotor: typical 10" prop, about 2x hover thrust
    max_thrust: float = field(default=15.0, metadata=doc("N", "maximum thrust per rotor"))
    # Gamma_i of eq. 30; empty means the paper's pattern (+1 even, -1 odd rotor number)
    spin_signs: tuple[int, ...] = field(
        default=(),
        metadata=doc("", "rotor spin signs Gamma_i (structural; empty: +1 even, -1 odd rotor number)", structural=True),
    )
    # s, tau of each rotor's speed lag w_dot = (w_cmd - w) / tau (docs/model.md "Rotors"). 0 is
    # the paper's ideal actuator (thrust = command, bit for bit). Recommended 0.02: RotorS'
    # motor model of the firefly (the source of torque_ratio above) spins up with 0.0125 s and
    # down with 0.025 s; a 10" propeller on a 350-400 KV motor measures 0.02-0.05 s.
    time_constant: float = field(
        default=0.0, metadata=doc("s", "rotor speed time constant tau (0: ideal, thrust follows the command)")
    )
    # rad/s, the speed at max_thrust: a 10" x 4.7" propeller's static thrust coefficient
    # C_T = 0.11 (UIUC propeller data, Brandt and Selig, AIAA 2011-1255) gives
    # T = C_T rho n^2 D^4 = 15 N at n = 164 rev/s (1030 rad/s) at sea level. It sets
    # k_f = max_thrust / max_speed^2 (N s^2) and k_m = torque_ratio k_f.
    max_speed: float = field(default=1030.0, metadata=doc("rad/s", "rotor speed at max_thrust (sets k_f)"))
    # rad/s, the idle speed a spinning rotor does not go below (0: may stop)
    min_speed: float = field(default=0.0, metadata=doc("rad/s", "lowest rotor speed"))
    # kg/rad, k_d of the rotor drag (H-force) H = -k_d w v_inplane at each hub (rotorpy's
    # rotor drag; its AscTec Hummingbird 1.19e-4 with 8" propellers). 0: none.
    drag_coefficient: float = field(default=0.0, metadata=doc("kg/rad", "rotor drag (H-force) coefficient k_d"))
    # kg/rad, k_z of the induced-inflow drag along the rotor axis, -k_z w v_axial (rotorpy's;
    # its Hummingbird 2.32e-4). 0: none.
    inflow_coefficient: float = field(default=0.0, metadata=doc("kg/rad", "rotor axial inflow drag coefficient k_z"))
    # kg m^2, J_r of each rotor (propeller and motor bell) about its spin axis: its spin
    # momentum's gyroscopic torque and spin-up reaction on the UAV (docs/model.md "Rotors").
    # 0: none (the paper). About 1e-4 for this class: a 10" propeller of 18 g as a slender rod,
    # m D^2 / 12 = 9.7e-5, plus a 350-400 KV motor's bell, 30 g at 20 mm, 1.2e-5.
    inertia: float = field(default=0.0, metadata=doc("kg.m2", "rotor spin inertia J_r (0: no gyroscopic torque)"))

    def __post_init__(self) -> None:
        _integer("rotors", "count", self.count, 4, MAX_ROTORS)
        _positive("rotors", self, "radius", "max_thrust", "max_speed")
        _non_negative(
            "rotors",
            self,
            "torque_ratio",
            "time_constant",
            "min_speed",
            "drag_coefficient",
            "inflow_coefficient",
            "inertia",
        )
        _check(
            "rotors",
            "min_speed",
            self.min_speed,
            self.min_speed < self.max_speed,
            f"below rotors.max_speed = {self.max_speed!r}",
        )
        c = self.cant_deg
        _check("rotors", "cant_deg", c, _finite(c) and 0.0 <= c < 90.0, "in [0, 90) degrees")
        s = self.spin_signs
        ok = len(s) == 0 or (len(s) == self.count and all(v in (-1, 1) for v in s))
        _check("rotors", "spin_signs", s, ok, f"empty or {self.count} values of +1/-1")

    @property
    def gamma(self) -> tuple[int, ...]:
        """Spin sign Gamma_i of rotor i = 1..n (eq. 30)."""
        if self.spin_signs:
            return tuple(self.spin_signs)
        return tuple(1 if i % 2 == 0 else -1 for i in range(1, self.count + 1))

    @property
    def thrust_coefficient(self) -> float:
        """k_f (N s^2 / rad^2): thrust T = k_f w^2, from max_thrust at max_speed."""
        return self.max_thrust / self.max_speed**2


#: Most curvature modes per bending direction (``ArmParams.modes``): 4 modes already
#: converge to the rod reference within its pieces' error (benchmarks/bench_arm_modes.py).
MAX_MODES = 4
#: Tendon routings (``ArmParams.routing``).
ROUTINGS = ("continuous", "disks")


@dataclass(frozen=True)
class ArmParams:
    """Constant-curvature tendon-driven continuum arm hanging below the UAV."""

    length: float = field(default=0.5, metadata=doc("m", "arm length l"))  # m, Till, Aloi, Rucker, IJRR 2019
    # Pa, spring steel backbone, same source
    youngs_modulus: float = field(default=207e9, metadata=doc("Pa", "backbone Young's modulus E"))
    backbone_radius: float = field(default=0.675e-3, metadata=doc("m", "backbone radius"))  # m, same source
    # kg/m^3, spring steel, same source
    density: float = field(default=8000.0, metadata=doc("kg/m3", "backbone density"))
    # equally spaced at s = j l / n, same source
    disk_count: int = field(default=8, metadata=doc("", "number of spacer disks"))
    # kg, same source (total arm about 24 g)
    disk_mass: float = field(default=2.5e-3, metadata=doc("kg", "mass of one disk"))
    disk_radius: float = field(default=0.02, metadata=doc("m", "disk radius"))  # m, same source (thin-disk inertia)
    # N m s/rad, mu_b (Kelvin-Voigt 5e-4 N m^2 s over l)
    bending_damping: float = field(default=1e-3, metadata=doc("N.m.s/rad", "bending damping mu_b"))
    # multiplies the Euler-Bernoulli energy E I theta^2 / (2 l); 4 reproduces eq. 22
    elastic_factor: float = field(default=1.0, metadata=doc("1", "factor on E I theta^2 / (2 l) (4 = paper eq. 22)"))
    # m, arm base below the UAV centre of mass along -Z_q
    base_offset: float = field(default=0.0, metadata=doc("m", "arm base below the UAV centre of mass"))
    # Gauss-Legendre nodes for the backbone integrals (B to about 1e-11 up to theta = pi)
    quadrature_nodes: int = field(default=8, metadata=doc("", "Gauss-Legendre nodes"))
    # rad, where the bending end stop engages: at theta = pi the constant-curvature arm's tip
    # comes up level with its base, 2 l / pi = 0.32 m out, where the rotors' 10" propellers
    # sweep 0.22 .. 0.48 m from the centre (rotors.radius 0.35 m). The backbone's bending
    # stress there, E r_b theta / l = 0.88 GPa, is still below spring steel's yield (above
    # 1 GPa), so the elastic model holds up to the limit (and a little past it).
    max_bending: float = field(
        default=math.pi,
        metadata=doc(
            "rad", "bending angle theta (with curvature modes: the backbone's total turning) where the end stop engages"
        ),
    )
    # N m/rad, the end stop at max_bending: the tendon drive's travel limit (the servo's angle
    # limit, set where the spool has wound the tendon to theta = max_bending) seen through the
    # taut tendon, a penalty on theta - max_bending (docs/model.md, "The bending end stop").
    # Chosen for the integrators, not measured: 2.6 N m/rad is 39 times k_el, so a pull of
    # 20 N (0.3 N m, 0.088 N m past what holds pi) rests 0.034 rad past the limit, and with
    # the one-section arm's inertia at the limit (2.6e-4 kg m^2) it rings at 100 rad/s,
    # omega h = 1 at the plant's 0.01 s RK4 step. 0 turns the stop off.
    stop_stiffness: float = field(default=2.6, metadata=doc("N.m/rad", "bending end stop stiffness (0: no stop)"))
    # 1, the stop's damping as a fraction of critical for the arm's effective inertia at the
    # limit (computed per model): critical, so that the arm meets the stop as a plastic impact
    # (restitution 0, a tendon against a stopped spool does not throw the arm back)
    stop_damping_ratio: float = field(
        default=1.0, metadata=doc("1", "bending end stop damping as a fraction of critical")
    )
    # curvature modes per bending direction (Legendre polynomials in s, issue #14): 1 is the
    # paper's single constant-curvature section; 2 already meets the Kirchhoff rod reference
    # within 0.1 % statically (tests/test_arm_modes.py), each mode adds two coordinates
    # an ordinary plant FMU parameter: the FMU's modal outputs are sized for MAX_MODES
    modes: int = field(
        default=1,
        metadata=doc(
            "", f"curvature modes per bending direction, 1..{MAX_MODES} (1 = the paper's constant-curvature section)"
        ),
    )
    # how the tendons pull: "continuous" is the paper's idealisation (eqs. 31-35, today's
    # D_ten, felt by the first mode only); "disks" runs them in straight segments between the
    # disk holes, as built (1.6 % more bending at 2 N, tests/test_rod_reference.py)
    routing: str = field(
        default="continuous",
        metadata=doc("", 'tendon routing: "continuous" (paper) or "disks" (straight between disk holes)'),
    )
    # 1, C_d of the backbone as a circular cylinder in cross-flow: its drag per unit length is
    # -rho/2 C_d d |v_n| v_n with d = 2 backbone_radius (docs/model.md "Aerodynamics"); a
    # cylinder at Re 1e2..1e5 has about 1.2 (Hoerner, Fluid-Dynamic Drag, 1965, ch. 3). 0: none.
    drag_coefficient: float = field(default=0.0, metadata=doc("1", "backbone cross-flow drag coefficient C_d"))

    def __post_init__(self) -> None:
        _positive("arm", self, "length", "youngs_modulus", "backbone_radius", "elastic_factor")
        m = self.max_bending
        _check(
            "arm",
            "max_bending",
            m,
            _finite(m) and 0.0 < m <= 2.0 * math.pi,
            "in (0, 2 pi] rad (past 2 pi the constant-curvature arm closes on itself)",
        )
        _non_negative(
            "arm",
            self,
            "density",
            "disk_mass",
            "disk_radius",
            "bending_damping",
            "base_offset",
            "stop_stiffness",
            "stop_damping_ratio",
            "drag_coefficient",
        )
        _integer("arm", "disk_count", self.disk_count, 0, MAX_DISKS)
        _integer("arm", "quadrature_nodes", self.quadrature_nodes, 1, MAX_QUADRATURE_NODES)
        ok = isinstance(self.modes, int) and not isinstance(self.modes, bool) and 1 <= self.modes <= MAX_MODES
        _check("arm", "modes", self.modes, ok, f"an integer in 1..{MAX_MODES}")
        _check("arm", "routing", self.routing, self.routing in ROUTINGS, f"one of {', '.join(map(repr, ROUTINGS))}")
        _check(
            "arm",
            "routing",
            self.routing,
            self.routing != "disks" or self.disk_count > 0,
            '"continuous" when the arm has no disks (arm.disk_count = 0) to route the tendons through',
        )
        _check(
            "arm",
            "density",
            self.density,
            self.density > 0 or (self.disk_count > 0 and self.disk_mass > 0),
            "> 0 unless the disks carry mass (the arm needs inertia)",
        )

    @property
    def modal(self) -> bool:
        """Whether the arm is in curvature modes (more than the paper's one section, or the
        tendons routed through the disks): then ``make_model`` builds the modal model."""
        return self.modes > 1 or self.routing == "disks"

    @property
    def area(self) -> float:
        """Backbone cross-section area A_s (m^2)."""
        return math.pi * self.backbone_radius**2

    @property
    def second_moment(self) -> float:
        """Backbone area moment I_s = pi r^4 / 4 (m^4)."""
        return math.pi * self.backbone_radius**4 / 4.0

    @property
    def bending_stiffness(self) -> float:
        """k_el = elastic_factor E I / l (N m/rad): U_el = k_el theta^2 / 2 (eq. 22 corrected)."""
        return self.elastic_factor * self.youngs_modulus * self.second_moment / self.length

    @property
    def mass(self) -> float:
        """Backbone plus disks (kg)."""
        return self.density * self.area * self.length + self.disk_count * self.disk_mass


@dataclass(frozen=True)
class TendonParams:
    """Three tendons at distance r from the backbone (eqs. 31-35)."""

    # m, r: Till, Aloi, Rucker, IJRR 2019
    offset: float = field(default=0.015, metadata=doc("m", "tendon distance r from the backbone"))
    # deg from X_q, paper sec. 4
    angles_deg: tuple[float, float, float] = field(
        default=(0.0, 120.0, -120.0), metadata=doc("deg", "tendon angles from X_q")
    )
    # N: what holds the default arm at arm.max_bending = pi, F r = k_el theta with
    # k_el = E I / l = 0.0675 N m/rad: 0.0675 pi / 0.015 = 14.1 N (the MX-28's 2.5 N m stall
    # torque on a 25 mm spool could pull 100 N, which would bend this arm to 22 rad). The
    # paper's flights use at most 10.5 N (docs/results/summary.md).
    max_tension: float = field(default=14.0, metadata=doc("N", "maximum tendon tension"))

    def __post_init__(self) -> None:
        _positive("tendons", self, "offset", "max_tension")
        a = self.angles_deg
        ok = len(a) == 3 and all(_finite(v) for v in a)
        _check("tendons", "angles_deg", a, ok, "three finite angles in degrees")
        if ok:
            # any direction in the bending plane must be reachable with F >= 0:
            # the three tendon directions must not all lie in one half plane
            gaps = sorted(math.radians(v) % (2 * math.pi) for v in a)
            spacing = [gaps[1] - gaps[0], gaps[2] - gaps[1], 2 * math.pi - gaps[2] + gaps[0]]
            _check(
                "tendons",
                "angles_deg",
                a,
                max(spacing) < math.pi,
                "spread so that no gap between neighbours reaches 180 degrees",
            )


@dataclass(frozen=True)
class EnvironmentParams:
    """Surroundings."""

    # m/s^2, standard gravity (world ENU: gravity is -g e3)
    gravity: float = field(default=9.80665, metadata=doc("m/s2", "gravitational acceleration"))
    # ground plane z = ground_height under the landing-gear feet (off: the paper's free flight)
    ground: bool = field(
        default=False, metadata=doc("", "ground plane under the landing gear on (off for free flight)")
    )
    ground_height: float = field(default=0.0, metadata=doc("m", "height of the ground plane"))  # m
    # per foot: 2 mm static deflection under a quarter of the 34 N weight
    ground_stiffness: float = field(default=4300.0, metadata=doc("N/m", "contact stiffness per foot"))  # N/m
    # N s/m, about critical for a quarter of the mass
    ground_damping: float = field(default=120.0, metadata=doc("N.s/m", "contact damping per foot"))
    ground_friction: float = field(default=0.5, metadata=doc("1", "Coulomb friction coefficient"))
    # slip speed below which friction is regularized: friction at the feet, 0.6 m below the
    # centre of mass, damps pitch and roll at about 1000 1/s with this value
    ground_slip_speed: float = field(default=0.1, metadata=doc("m/s", "slip speed below which friction is regularized"))
    # kg/m^3, ISA sea level (ISO 2533): the air the drag of the body, rotors' inflow and arm is in
    air_density: float = field(default=1.225, metadata=doc("kg/m3", "air density"))

    def __post_init__(self) -> None:
        _non_negative("environment", self, "gravity", "ground_damping", "ground_friction", "air_density")
        _positive("environment", self, "ground_stiffness", "ground_slip_speed")
        _check("environment", "ground", self.ground, isinstance(self.ground, bool), "true or false")
        _check("environment", "ground_height", self.ground_height, _finite(self.ground_height), "a finite number")


#: the exponent of Hertz's law f = k d^n for a sphere on a flat (Johnson 1985, ch. 4)
HERTZ_EXPONENT = 1.5
#: the kinds of contact surface (``kernels.contact``: their code is the index here)
SURFACE_KINDS = ("plane", "box", "cylinder")


@dataclass(frozen=True)
class Surface:
    """One rigid surface the arm tip can touch (``[[contact.surfaces]]``; in a scenario
    ``[[world.surfaces]]``). A plane through ``center`` with outward unit ``normal``; an
    axis-aligned box of full edge lengths ``size`` around ``center``; a cylinder (a pipe) of
    ``radius`` and ``length`` along the unit ``axis`` through ``center``."""

    kind: str = field(default="plane", metadata=doc("", "plane, box or cylinder"))
    center: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0), metadata=doc("m", "a point of the plane, the box's or cylinder's centre, world")
    )
    normal: tuple[float, float, float] = field(
        default=(0.0, 0.0, 1.0), metadata=doc("1", "plane: outward normal, world")
    )
    size: tuple[float, float, float] = field(
        default=(1.0, 1.0, 1.0), metadata=doc("m", "box: edge lengths along world x, y, z")
    )
    axis: tuple[float, float, float] = field(
        default=(0.0, 0.0, 1.0), metadata=doc("1", "cylinder: axis direction, world")
    )
    radius: float = field(default=0.1, metadata=doc("m", "cylinder: radius"))
    length: float = field(default=1.0, metadata=doc("m", "cylinder: length along its axis"))

    def check(self, name: str) -> None:
        """Refuse a bad surface, naming it (``name``, e.g. ``contact.surfaces[1]``)."""
        _check(name, "kind", self.kind, self.kind in SURFACE_KINDS, f"one of {', '.join(SURFACE_KINDS)}")
        for key in ("center", "normal", "size", "axis"):
            v = getattr(self, key)
            _check(name, key, v, len(v) == 3 and all(_finite(x) for x in v), "three finite numbers")
        for key in ("normal", "axis"):
            v = getattr(self, key)
            _check(name, key, v, math.hypot(*v) > 0.0, "a direction (not zero)")
        _check(name, "size", self.size, all(x > 0 for x in self.size), "three lengths > 0")
        _positive(name, self, "radius", "length")


def _surface(name: str, value: Any) -> Surface:
    """A Surface of a table (``{kind = "plane", ...}``), its keys and values refused by name."""
    if isinstance(value, Surface):
        value.check(name)
        return value
    if not isinstance(value, dict):
        raise ParameterError(f"{name} = {toml_format.shown(value)} is invalid: must be a table (kind, center, ...)")
    types = {f.name: str(f.type) for f in dataclasses.fields(Surface)}
    unknown = set(value) - set(types)
    if unknown:
        raise ParameterError(
            f"unknown surface key(s) {', '.join(f'{name}.{u}' for u in sorted(unknown))}; known: {', '.join(types)}"
        )
    surface = Surface(**{k: _typed(f"{name}.{k}", types[k], v) for k, v in value.items()})
    surface.check(name)
    return surface


@dataclass(frozen=True)
class ContactParams:
    """Contact of the arm tip with rigid surfaces (none by default: the paper's free flight).

    Normal force Hunt-Crossley, f_n = k d^n (1 + 3/2 alpha d_dot) (Hunt & Crossley, J. Appl.
    Mech. 42, 1975; the 3/2 alpha form of Marhefka & Orin, IEEE T-SMC A 29, 1999), with the
    Hertz exponent n = 3/2 and k = 4/3 E* sqrt(R) of a sphere on a flat (Johnson, Contact
    Mechanics, 1985, ch. 4); friction regularized Coulomb (``kernels.contact``)."""

    surfaces: tuple[Surface, ...] = field(
        default=(), metadata=doc("", "the surfaces ([[contact.surfaces]])", structural=True)
    )
    # a silicone-rubber hemispherical tip (E = 1 MPa, nu = 0.5: E* = E / (1 - nu^2) = 1.33 MPa,
    # R = 10 mm) on a rigid (steel or concrete) surface: k = 4/3 E* sqrt(R) = 1.78e5 N/m^1.5
    modulus: float = field(
        default=1.0e6 / (1.0 - 0.5**2), metadata=doc("Pa", "effective modulus E* of the tip on the surface")
    )
    tip_radius: float = field(default=0.01, metadata=doc("m", "radius of the tip's hemisphere (Hertz)"))
    # s/m: Marhefka & Orin (1999) report alpha 0.08-0.32 s/m; rubber's restitution e ~ 1 - alpha v
    dissipation: float = field(default=0.2, metadata=doc("s/m", "Hunt-Crossley damping factor alpha"))
    # rubber on dry concrete, commonly tabulated 0.6-0.85 (engineering friction tables): the low end
    friction: float = field(default=0.6, metadata=doc("1", "Coulomb friction coefficient mu"))
    # m/s, the slip speed below which friction is regularized (sticks as a viscous creep)
    slip_speed: float = field(default=1e-3, metadata=doc("m/s", "slip speed of the regularized friction"))

    @property
    def stiffness(self) -> float:
        """Hertz's k = 4/3 E* sqrt(R) of a sphere on a flat (N/m^1.5)."""
        return 4.0 / 3.0 * self.modulus * math.sqrt(self.tip_radius)

    @property
    def exponent(self) -> float:
        """Hertz's exponent n = 3/2 of the normal law k d^n."""
        return HERTZ_EXPONENT

    def __post_init__(self) -> None:
        _positive("contact", self, "modulus", "tip_radius", "slip_speed")
        _non_negative("contact", self, "dissipation", "friction")
        object.__setattr__(
            self, "surfaces", tuple(_surface(f"contact.surfaces[{i + 1}]", s) for i, s in enumerate(self.surfaces))
        )


_SECTIONS = {
    "uav": UAVParams,
    "rotors": RotorParams,
    "arm": ArmParams,
    "tendons": TendonParams,
    "environment": EnvironmentParams,
    "contact": ContactParams,
}


@dataclass(frozen=True)
class ACMSParams:
    """All physical parameters of the aerial continuum manipulation system."""

    uav: UAVParams = field(default_factory=UAVParams)
    rotors: RotorParams = field(default_factory=RotorParams)
    arm: ArmParams = field(default_factory=ArmParams)
    tendons: TendonParams = field(default_factory=TendonParams)
    environment: EnvironmentParams = field(default_factory=EnvironmentParams)
    contact: ContactParams = field(default_factory=ContactParams)

    def __post_init__(self) -> None:
        # the world's physics (rotor lag, drag) is compiled for the one-section arm only
        if self.arm.modal:
            for key, value in (
                ("rotors.time_constant", self.rotors.time_constant),
                ("rotors.inertia", self.rotors.inertia),
                ("rotors.drag_coefficient", self.rotors.drag_coefficient),
                ("rotors.inflow_coefficient", self.rotors.inflow_coefficient),
                ("uav.frontal_area", max(self.uav.frontal_area)),
                ("arm.drag_coefficient", self.arm.drag_coefficient),
            ):
                if value != 0.0:
                    raise ParameterError(
                        f"{key} = {value!r} is invalid with the modal arm (arm.modes > 1 or "
                        f'arm.routing = "disks"): rotor lag, rotor inertia and drag are modelled for the '
                        f"one-section arm only; must be 0"
                    )

    @property
    def aerodynamic(self) -> bool:
        """Whether any drag acts (a body, rotor or arm drag coefficient and the air's density > 0)."""
        return (
            self.environment.air_density > 0.0
            and (max(self.uav.frontal_area) * self.uav.drag_coefficient > 0.0 or self.arm.drag_coefficient > 0.0)
            or self.rotors.drag_coefficient > 0.0
            or self.rotors.inflow_coefficient > 0.0
        )

    @property
    def total_mass(self) -> float:
        """UAV plus arm (kg)."""
        return self.uav.mass + self.arm.mass

    # --- dictionaries and files -------------------------------------------------
    def to_dict(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for name in _SECTIONS:
            sec = getattr(self, name)
            out[name] = {f.name: _plain(getattr(sec, f.name)) for f in dataclasses.fields(sec)}
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], prefix: str = "") -> "ACMSParams":
        """Build from nested ``{section: {name: value}}``; unknown names and values of the
        wrong type (a boolean for a number, a string for a boolean) are refused by name.
        ``prefix`` goes before the names in messages (``plant.`` in a scenario)."""
        if not isinstance(data, dict):
            raise ParameterError(f"{prefix.rstrip('.') or 'parameters'} must be a table of [section] tables")
        sections = {}
        for key, values in data.items():
            if key not in _SECTIONS:
                raise ParameterError(f"unknown parameter section {prefix}{key!r}; known: {', '.join(_SECTIONS)}")
            if not isinstance(values, dict):
                raise ParameterError(f"section {prefix}{key} must be a table of name = value ([{prefix}{key}])")
            sections[key] = _build_section(key, values, prefix)
        return cls(**sections)

    @classmethod
    def from_toml(cls, path: str | Path) -> "ACMSParams":
        """A parameter file; a TOML syntax error names the file."""
        data = toml_format.load_file(path, "parameter")
        return cls.from_dict(data)

    def to_toml(self, path: str | Path | None = None) -> str:
        text = toml_format.dumps(self.to_dict())
        if path is not None:
            Path(path).write_text(text)
        return text

    def replace(self, **dotted: Any) -> "ACMSParams":
        """Copy with values changed by dotted name, e.g. ``replace(**{"arm.length": 0.6})``."""
        data = self.to_dict()
        for key, value in dotted.items():
            section, _, name = key.partition(".")
            if section not in data or name not in data[section]:
                raise ParameterError(f"unknown parameter {key!r}")
            data[section][name] = value
        return ACMSParams.from_dict(data)


def _typed(name: str, annotation: str, value: Any) -> Any:
    """value checked against a field's annotation (float, int, bool, tuple[...] of them):
    booleans are never numbers, numbers never booleans, strings neither."""

    def refuse(rule: str):
        raise ParameterError(f"{name} = {toml_format.shown(value)} is invalid: must be {rule}")

    if annotation == "bool":
        if not isinstance(value, bool):
            refuse("true or false (TOML booleans, lower case)")
        return value
    if annotation == "int":
        if not is_integer(value):
            refuse("an integer")
        return value
    if annotation == "float":
        if not is_number(value):
            refuse("a number")
        return float(value)
    if annotation == "str":
        if not isinstance(value, str):
            refuse("a string")
        return value
    if annotation == "tuple[Surface, ...]":
        if not isinstance(value, (list, tuple)):
            refuse("a list of surface tables ([[contact.surfaces]])")
        return tuple(_surface(f"{name}[{i + 1}]", v) for i, v in enumerate(value))
    if annotation.startswith("tuple["):
        inner = "int" if annotation.startswith("tuple[int") else "float"
        ok = is_integer if inner == "int" else is_number
        if not isinstance(value, (list, tuple)) or not all(ok(v) for v in value):
            refuse(f"a list of {'integers' if inner == 'int' else 'numbers'}")
        return tuple(value)
    return value


def _build_section(key: str, values: dict[str, Any], prefix: str = ""):
    cls = _SECTIONS[key]
    types = {f.name: f.type for f in dataclasses.fields(cls)}
    unknown = set(values) - set(types)
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) {', '.join(f'{prefix}{key}.{u}' for u in sorted(unknown))}; "
            f"known in [{prefix}{key}]: {', '.join(types)}"
        )
    kwargs = {name: _typed(f"{prefix}{key}.{name}", str(types[name]), value) for name, value in values.items()}
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        if prefix:
            raise ParameterError(f"{prefix}{exc}") from None
        raise


def _plain(v: Any) -> Any:
    if isinstance(v, Surface):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    return [_plain(x) for x in v] if isinstance(v, tuple) else v

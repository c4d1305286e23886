"""A dynamic reference for the arm's tip step: the hanging clamped arm as a linear FE beam.

Nothing here calls the package's kinematics or dynamics; only the parameter dataclasses
are read (``HangingBeam.from_params``). The arm hangs straight down from its clamped base
under gravity; a small horizontal tip force bends it in one plane, so the deflection w(s)
(m, along X of the base frame, s the arc length from the base) obeys the Euler-Bernoulli
beam linearized about the hanging equilibrium::

    rho A w_tt - (rho I w_tts)_s + (E I w_ss)_ss - (T w_s)_s + damping = point loads

with the axial tension of the weight below s, T(s) = g (rho A (l - s) + m_d #{disks beyond s}),
entering as geometric stiffness (a hanging arm is stiffened by it: the default arm's static tip
deflection is 5 % below the plain cantilever's, 21 % with the disks' weight). The disks are
point masses m_d with the thin-disk rotary inertia m_d r_d^2 / 4 at s_j = j l / n.
Discretisation: ``elements`` equal cubic Hermite elements (the disks on nodes), consistent
mass including the section's rotary inertia rho I, element matrices by 4-point Gauss
quadrature (exact: the integrands are polynomials of degree <= 6, T linear within an element).

Damping: the model's Kelvin-Voigt bending damping (``ArmParams.bending_damping`` mu_b,
N m s/rad, dissipation mu_b |u_dot|^2 / 2 of the CC section, u = l kappa) is a viscous
bending moment c kappa_dot with c = mu_b l, i.e. the elastic stiffness times
beta = mu_b / k_el = mu_b l / (E I) (s). The beam takes C = beta K_el: stiffness-
proportional damping with the same ratio, on the elastic stiffness only (the modal arm damps
its curvature, not the tension's contribution).

Step response (from rest at the hanging equilibrium, a constant tip force from t = 0):
exact, by the eigenvectors of the first-order system x' = A x + b (in the undamped modes,
scaled; ``step_response``), x(t) = V diag((exp(lambda t) - 1) / lambda) V^-1 b; the peak is
located on a fine time grid and refined by a bounded scalar search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eig, eigh, solve
from scipy.optimize import minimize_scalar

from acms_fmu.model.params import ACMSParams

DEFAULT_ELEMENTS = 160
GAUSS_POINTS = 4
PEAK_GRID = 20000  # samples of the step response when locating its peak


@dataclass(frozen=True)
class HangingBeam:
    """The arm as a clamped Euler-Bernoulli beam hanging under gravity (SI units)."""

    length: float  # m
    bending_stiffness: float  # E I, N m^2
    line_density: float  # rho A, kg/m
    section_inertia: float  # rho I, kg m (rotary inertia per length)
    disk_count: int  # disks at s_j = j l / n
    disk_mass: float  # kg
    disk_inertia: float  # kg m^2, transverse
    gravity: float  # m/s^2
    damping_ratio: float  # beta (s): C = beta K_el

    @classmethod
    def from_params(cls, params: ACMSParams | None = None, *, disks: bool = True, damped: bool = True) -> "HangingBeam":
        """The default (or given) arm; ``disks=False`` for the bare backbone, ``damped=False``
        without its bending damping."""
        p = params if params is not None else ACMSParams()
        arm = p.arm
        n = arm.disk_count if disks else 0
        e_i = arm.elastic_factor * arm.youngs_modulus * arm.second_moment
        return cls(
            length=arm.length,
            bending_stiffness=e_i,
            line_density=arm.density * arm.area,
            section_inertia=arm.density * arm.second_moment,
            disk_count=n,
            disk_mass=arm.disk_mass if n else 0.0,
            disk_inertia=0.25 * arm.disk_mass * arm.disk_radius**2 if n else 0.0,
            gravity=p.environment.gravity,
            damping_ratio=arm.bending_damping * arm.length / e_i if damped else 0.0,  # mu_b / k_el
        )

    def tension(self, s) -> np.ndarray:
        """Axial tension T(s) (N) of the hanging arm, just beyond s (a disk at s hangs below it)."""
        s = np.asarray(s, dtype=float)
        disks = np.arange(1, self.disk_count + 1) * self.length / max(self.disk_count, 1)
        beyond = (disks[None, :] > s[..., None] * (1 + 1e-12)).sum(axis=-1) if self.disk_count else 0
        return self.gravity * (self.line_density * (self.length - s) + self.disk_mass * beyond)

    def matrices(self, elements: int = DEFAULT_ELEMENTS):
        """(M, K_el, K_g) over the free DOFs (w, w_s) of nodes 1..elements (node 0 clamped)."""
        if not isinstance(elements, int) or elements < 1 or (self.disk_count and elements % self.disk_count):
            raise ValueError(
                f"elements must be a positive multiple of the disk count {self.disk_count}, got {elements!r}"
            )
        h = self.length / elements
        x, wq = np.polynomial.legendre.leggauss(GAUSS_POINTS)
        xi = 0.5 * (x + 1.0)  # in [0, 1]
        # cubic Hermite shape functions on [0, h] for (w_a, w_s,a, w_b, w_s,b) and their s-derivatives
        n0 = np.stack(
            [1 - 3 * xi**2 + 2 * xi**3, h * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3, h * (xi**3 - xi**2)],
            axis=1,
        )
        n1 = (
            np.stack(
                [-6 * xi + 6 * xi**2, h * (1 - 4 * xi + 3 * xi**2), 6 * xi - 6 * xi**2, h * (3 * xi**2 - 2 * xi)],
                axis=1,
            )
            / h
        )
        n2 = np.stack([-6 + 12 * xi, h * (-4 + 6 * xi), 6 - 12 * xi, h * (6 * xi - 2)], axis=1) / h**2
        w = 0.5 * h * wq
        me = self.line_density * np.einsum("g,gi,gj->ij", w, n0, n0) + self.section_inertia * np.einsum(
            "g,gi,gj->ij", w, n1, n1
        )
        ke = self.bending_stiffness * np.einsum("g,gi,gj->ij", w, n2, n2)
        size = 2 * (elements + 1)
        M, K, G = (np.zeros((size, size)) for _ in range(3))
        for e in range(elements):
            dofs = slice(2 * e, 2 * e + 4)
            M[dofs, dofs] += me
            K[dofs, dofs] += ke
            # the tension just inside the element (a disk on its end node hangs below it)
            t = self.tension(e * h + xi * h * (1 - 1e-9) + 1e-12 * h)
            G[dofs, dofs] += np.einsum("g,gi,gj->ij", w * t, n1, n1)
        for j in range(1, self.disk_count + 1):
            node = j * elements // self.disk_count
            M[2 * node, 2 * node] += self.disk_mass
            M[2 * node + 1, 2 * node + 1] += self.disk_inertia
        free = slice(2, size)
        return M[free, free], K[free, free], G[free, free]

    def static_tip_deflection(self, force: float, elements: int = DEFAULT_ELEMENTS) -> float:
        """Tip deflection (m) under a horizontal tip force (N) at rest."""
        _, K, G = self.matrices(elements)
        b = np.zeros(K.shape[0])
        b[-2] = force
        return float(solve(K + G, b, assume_a="sym")[-2])

    def step_response(self, force: float, elements: int = DEFAULT_ELEMENTS) -> "StepResponse":
        """The tip's response to a horizontal tip force (N) applied from rest at t = 0."""
        M, K, G = self.matrices(elements)
        n = K.shape[0]
        # in the undamped modes (M-orthonormal Phi, K + G -> Omega^2) scaled as y = Omega eta,
        # eta' = (y, y') / Omega: A = [[0, Omega], [-Omega, -Phi^T C Phi]] is close to normal,
        # which keeps the eigenvectors of the heavily damped high modes well conditioned
        omega2, phi = eigh(K + G, M)
        omega = np.sqrt(omega2)
        damping = self.damping_ratio * phi.T @ K @ phi
        A = np.block([[np.zeros((n, n)), np.diag(omega)], [-np.diag(omega), -damping]])
        b = np.concatenate([np.zeros(n), phi[-2] * force])  # modal loads Phi^T f, f at the tip's w
        lam, V = eig(A)
        tip = np.concatenate([phi[-2] / omega, np.zeros(n)])  # w_tip = Phi_tip eta = Phi_tip y / Omega
        coef = (tip @ V) * np.linalg.solve(V, b)
        return StepResponse(
            eigenvalues=lam,
            coefficients=coef,
            static=self.static_tip_deflection(force, elements),
            frequencies=omega / (2 * math.pi),
        )


@dataclass
class StepResponse:
    """Tip deflection w(t) = sum_i c_i (exp(lambda_i t) - 1) / lambda_i of a tip step."""

    eigenvalues: np.ndarray  # lambda_i (1/s), complex
    coefficients: np.ndarray  # c_i (m/s), complex
    static: float  # m, the limit t -> infinity (from K w = f)
    frequencies: np.ndarray  # undamped natural frequencies (Hz), ascending

    def __call__(self, t) -> np.ndarray:
        """w_tip(t) (m) at times t (s)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.real(np.expm1(np.outer(t, self.eigenvalues)) @ (self.coefficients / self.eigenvalues))

    def peak(self, duration: float) -> tuple[float, float]:
        """(peak tip deflection (m), its time (s)) within [0, duration]."""
        t = np.linspace(0.0, duration, PEAK_GRID + 1)
        w = self(t)
        i = int(np.argmax(w))
        lo, hi = t[max(i - 1, 0)], t[min(i + 1, t.size - 1)]
        best = minimize_scalar(lambda x: -self(x)[0], bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
        return (float(-best.fun), float(best.x)) if -best.fun >= w[i] else (float(w[i]), float(t[i]))

"""The wind: a constant mean, a discrete 1-cosine gust (MIL-F-8785C sec. 3.7.2.3) and Dryden
turbulence (MIL-HDBK-1797 sec. 4.9.1, low altitude), as the velocity of the air (m/s, world
ENU) held over each step of a run (docs/model.md "Wind").

The plant takes the wind as an input (``forces.INPUT_WIND``, the plant FMU's ``wind``); this
module makes it for the built-in runs. Pure: no I/O; the turbulence is seeded.

Dryden, low altitude (h in ft, 10 < h < 1000): L_w = h, L_u = 2 L_v = h / (0.177 +
0.000823 h)^1.2, sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4; the one-sided spectra
in omega (rad/s) for the airspeed V carrying the frozen turbulence past the vehicle are

    Phi_u(w) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2)
    Phi_v(w) = sigma_v^2 (2 L_v / (pi V)) (1 + 12 (L_v w / V)^2) / (1 + 4 (L_v w / V)^2)^2

and Phi_w as Phi_v with L_w (integral over w of each: sigma^2). u is along the mean wind's
horizontal direction (world x without one), v across it, w up. The forming filters
(sigma sqrt(2 L / V) / (1 + (L / V) s) and sigma sqrt(2 L / V) (1 + 2 sqrt(3) (L / V) s) /
(1 + 2 (L / V) s)^2, driven by unit white noise) are sampled exactly (their state's transition
and noise covariance over one step, Van Loan), from their stationary state: the samples have
the spectra's autocorrelation at every step and their variance from the first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.linalg import cholesky, expm, solve_continuous_lyapunov

from .params import ParameterError

FT = 0.3048  # m per ft
#: ft, the heights MIL-HDBK-1797's low-altitude model holds for
LOW_ALTITUDE_FT = (10.0, 1000.0)
#: m/s, the slowest airspeed that carries frozen turbulence past the vehicle: the filters'
#: time constants L / V (up to 300 m / V) stay below 10 minutes
MIN_AIRSPEED = 0.5


@dataclass(frozen=True)
class WindSettings:
    """The wind of a run (scenario keys ``wind.*``): all zero is still air."""

    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, world ENU
    gust_amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, the gust's peak V_m
    gust_start: float = 0.0  # s
    gust_rise: float = 1.0  # s, from 0 to V_m along (1 - cos) / 2 (the standard's d_m over the airspeed)
    gust_hold: float = 0.0  # s at V_m before it falls as it rose
    turbulence_intensity: float = 0.0  # m/s, sigma_u (= sigma_v) of the Dryden turbulence (0: none)
    turbulence_height: float = 10.0  # m above ground, sets the scale lengths and sigma_w
    turbulence_airspeed: float = 0.0  # m/s that carries the turbulence past (0: the mean wind's speed)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("mean", "gust_amplitude"):
            v = getattr(self, name)
            if len(v) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) and abs(x) <= 100.0 for x in v):
                raise ParameterError(
                    f"wind.{name.replace('_', '.', 1)} = {list(v)!r} is invalid: must be 3 "
                    "finite numbers within +-100 m/s (world x, y, z)"
                )
        for name, low in (
            ("gust_start", 0.0),
            ("gust_hold", 0.0),
            ("turbulence_intensity", 0.0),
            ("turbulence_airspeed", 0.0),
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= low):
                raise ParameterError(
                    f"wind.{name.replace('_', '.', 1)} = {v!r} is invalid: must be a finite number >= 0"
                )
        if not (math.isfinite(self.gust_rise) and self.gust_rise > 0):
            raise ParameterError(f"wind.gust.rise = {self.gust_rise!r} is invalid: must be a finite number > 0 (s)")
        h = self.turbulence_height
        lo, hi = (x * FT for x in LOW_ALTITUDE_FT)
        if not (math.isfinite(h) and lo <= h <= hi):
            raise ParameterError(
                f"wind.turbulence.height = {h!r} is invalid: must be within {lo:.3g}..{hi:.4g} m "
                "(MIL-HDBK-1797's low-altitude model)"
            )
        if self.turbulence_airspeed > 100.0:
            raise ParameterError(
                f"wind.turbulence.airspeed = {self.turbulence_airspeed!r} is invalid: must be within 0..100 m/s"
            )
        if self.turbulence_intensity > 0 and self.airspeed < MIN_AIRSPEED:
            raise ParameterError(
                f"wind.turbulence needs an airspeed of at least {MIN_AIRSPEED:g} m/s to carry it "
                f"past the vehicle (frozen turbulence): a wind.mean or wind.turbulence.airspeed; "
                f"it is {self.airspeed:.3g} m/s"
            )
        if self.turbulence_intensity > 100.0:
            raise ParameterError(
                f"wind.turbulence.intensity = {self.turbulence_intensity!r} is invalid: must be within 0..100 m/s"
            )

    @property
    def airspeed(self) -> float:
        """V (m/s) of the frozen turbulence: turbulence_airspeed, else the mean wind's speed."""
        return self.turbulence_airspeed or float(np.linalg.norm(self.mean))

    @property
    def still(self) -> bool:
        return not any(self.mean) and not any(self.gust_amplitude) and self.turbulence_intensity == 0.0


def dryden_scales(height_m: float, sigma_u: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """((L_u, L_v, L_w) m, (sigma_u, sigma_v, sigma_w) m/s) at a height (m), MIL-HDBK-1797 low altitude."""
    h = height_m / FT
    f = 0.177 + 0.000823 * h
    L_u = h / f**1.2 * FT
    return (L_u, 0.5 * L_u, h * FT), (sigma_u, sigma_u, sigma_u * f**0.4)


def dryden_psd(omega, axis: int, scale: float, sigma: float, airspeed: float):
    """MIL-HDBK-1797's one-sided Dryden spectrum (m^2/s^2 per rad/s) of axis 0 (u) or 1, 2
    (v, w) at omega (rad/s) for the scale length (m), intensity (m/s) and airspeed (m/s)."""
    x = scale * np.asarray(omega, dtype=float) / airspeed
    base = sigma**2 * 2.0 * scale / (math.pi * airspeed)
    if axis == 0:
        return base / (1.0 + x**2)
    return base * (1.0 + 12.0 * x**2) / (1.0 + 4.0 * x**2) ** 2


def _forming_filter(axis: int, scale: float, sigma: float, airspeed: float):
    """(A, B, C) of the forming filter whose output, driven by unit white noise, has the
    Dryden spectrum of the axis (the two-sided |H(jw)|^2 = pi Phi(w))."""
    T = scale / airspeed
    if axis == 0:
        return np.array([[-1.0 / T]]), np.array([[1.0 / T]]), np.array([[sigma * math.sqrt(2.0 * T)]])
    a = 2.0 * T  # (1 + a s)^2 below, and 1 + 2 sqrt(3) T s = 1 + sqrt(3) a s above
    A = np.array([[0.0, 1.0], [-1.0 / a**2, -2.0 / a]])
    B = np.array([[0.0], [1.0 / a**2]])
    C = sigma * math.sqrt(2.0 * T) * np.array([[1.0, math.sqrt(3.0) * a]])
    return A, B, C


def _sampled(A, B, dt):
    """(transition, noise covariance) of dx = A x dt + B dW over dt (Van Loan's exponential)."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = B @ B.T
    M[n:, n:] = A.T
    E = expm(M * dt)
    Ad = E[n:, n:].T
    return Ad, Ad @ E[:n, n:]


class Turbulence:
    """Dryden turbulence sampled every dt (s): ``next(n)`` gives the next n samples (n, 3),
    (u, v, w) in the turbulence axes, from a seeded generator, stationary from the first."""

    def __init__(self, settings: WindSettings, dt: float):
        V = settings.airspeed
        scales, sigmas = dryden_scales(settings.turbulence_height, settings.turbulence_intensity)
        self.filters = []
        # one generator per axis: the samples do not depend on how many are asked at a time
        for axis, seed in enumerate(np.random.SeedSequence(settings.seed).spawn(3)):
            rng = np.random.default_rng(seed)
            A, B, C = _forming_filter(axis, scales[axis], sigmas[axis], V)
            Ad, Qd = _sampled(A, B, dt)
            P = solve_continuous_lyapunov(A, -B @ B.T)  # the stationary state covariance
            x = cholesky(P, lower=True) @ rng.standard_normal(A.shape[0])
            self.filters.append([Ad, cholesky(0.5 * (Qd + Qd.T), lower=True), C[0], x, rng])

    def next(self, n: int) -> np.ndarray:
        out = np.empty((n, 3))
        for axis, f in enumerate(self.filters):
            Ad, Lq, C, x, rng = f
            f[3] = _filter(Ad, Lq, C, x, rng.standard_normal((n, x.size)), out[:, axis])
        return out


class WindField:
    """The wind held over each step k (at t = k dt) of a run: ``steps(k0, k1)`` gives
    rows k0..k1-1 (m/s, world). Asked in order (as a run steps), the turbulence goes on;
    asked out of order it starts again from its seed."""

    def __init__(self, settings: WindSettings | None, dt: float):
        self.settings = settings or WindSettings()
        self.dt = float(dt)
        self._restart()

    def _restart(self) -> None:
        s = self.settings
        self._next = 0
        self._turbulence = Turbulence(s, self.dt) if s.turbulence_intensity > 0 else None
        mean = np.asarray(s.mean, dtype=float)
        heading = math.atan2(mean[1], mean[0]) if math.hypot(mean[0], mean[1]) > 0 else 0.0
        c, si = math.cos(heading), math.sin(heading)
        self._axes = np.array([[c, -si, 0.0], [si, c, 0.0], [0.0, 0.0, 1.0]])  # (u, v, w) -> world

    def steps(self, k0: int, k1: int) -> np.ndarray:
        s = self.settings
        out = np.zeros((k1 - k0, 3))
        if s.still:
            return out
        t = np.arange(k0, k1) * self.dt
        out += np.asarray(s.mean, dtype=float)
        if any(s.gust_amplitude):
            out += np.outer(gust_shape(t, s.gust_start, s.gust_rise, s.gust_hold), s.gust_amplitude)
        if self._turbulence is not None:
            if k0 != self._next:
                self._restart()
                if k0 > 0:
                    self._turbulence.next(k0)
            _to_world(self._axes, self._turbulence.next(k1 - k0), out)
            self._next = k1
        return out

    def at(self, k: int) -> np.ndarray:
        """The wind held over step k (3,)."""
        return self.steps(k, k + 1)[0]


@njit(cache=True)
def _filter(Ad, Lq, C, x, white, out):
    """out[k] = C x_k with x_{k+1} = Ad x_k + Lq white[k]; returns the state after the last
    (loops, so that a sample does not depend on how many are made at once)."""
    x = x.copy()
    n = x.size
    nxt = np.empty(n)
    for k in range(out.size):
        y = 0.0
        for i in range(n):
            y += C[i] * x[i]
        out[k] = y
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += Ad[i, j] * x[j] + Lq[i, j] * white[k, j]
            nxt[i] = s
        x[:] = nxt
    return x


@njit(cache=True)
def _to_world(axes, uvw, out):
    """out[k] += axes uvw[k] for each row k."""
    for k in range(uvw.shape[0]):
        for i in range(3):
            out[k, i] += axes[i, 0] * uvw[k, 0] + axes[i, 1] * uvw[k, 1] + axes[i, 2] * uvw[k, 2]


def gust_shape(t, start: float, rise: float, hold: float):
    """MIL-F-8785C's discrete gust as a fraction of V_m at times t (s): (1 - cos(pi tau / rise)) / 2
    for tau = t - start in [0, rise], 1 for the hold, then falling as it rose (0 before and after)."""
    tau = np.asarray(t, dtype=float) - start
    up = 0.5 * (1.0 - np.cos(math.pi * np.clip(tau, 0.0, rise) / rise))
    down = 0.5 * (1.0 - np.cos(math.pi * np.clip(tau - rise - hold, 0.0, rise) / rise))
    return np.where(tau < 0.0, 0.0, up - down)

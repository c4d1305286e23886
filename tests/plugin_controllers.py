"""Controller classes for tests/test_plugins.py (bundled into FMUs there: one file)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from acms_fmu.control.controller_template import MyController


@dataclass
class CountedCommands:
    thrusts: np.ndarray
    tensions: np.ndarray
    delta: np.ndarray  # [updates so far, their dt summed (s), 0 ...]: shows how often update ran


class CountingController(MyController):
    """The template's gravity compensation with a state: the number of updates and the
    time they covered, reported as ``delta[1]`` and ``delta[2]``."""

    def __init__(self, nominal, tendon_rule: str = "force-sector"):
        super().__init__(nominal, tendon_rule)
        self.updates, self.elapsed = 0, 0.0

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt):
        out = super().update(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt)
        self.updates += 1
        self.elapsed += dt
        return CountedCommands(out.thrusts, out.tensions, np.array([self.updates, self.elapsed, 0, 0, 0, 0, 0, 0.0]))


class WrongLength(MyController):
    """Returns one thrust too few."""

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt):
        out = super().update(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt)
        out.thrusts = out.thrusts[:-1]
        return out


class ReturnsNaN(MyController):
    """Returns NaN thrusts (a division by a zero state, say)."""

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt):
        out = super().update(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt)
        out.thrusts = np.full_like(out.thrusts, np.nan)
        return out


class Exits(MyController):
    """Ends the process from its update."""

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt):
        raise SystemExit(0)


class NotAController:
    """Has no update method."""

    def __init__(self, nominal):
        self.nominal = nominal


class FailingAfter(MyController):
    """The template until ``good_updates`` updates have run, then ``fail()`` in each update
    (a copy for a warm-up counts its own)."""

    def __init__(self, nominal, good_updates: int = 3):
        super().__init__(nominal)
        self.good_updates, self.updates = good_updates, 0

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt):
        self.updates += 1
        if self.updates > self.good_updates:
            return self.fail()
        return super().update(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt)


class Stalling(FailingAfter):
    """An update that never returns, after the good ones."""

    def fail(self):
        while True:
            time.sleep(3600)


class Raising(FailingAfter):
    """A ZeroDivisionError, after the good updates."""

    def fail(self):
        return 1.0 / 0.0


class StallingConstructor(MyController):
    """A constructor that never returns."""

    def __init__(self, nominal):
        while True:
            time.sleep(3600)


class RaisingAtOnce(Raising):
    """A ZeroDivisionError in the first update (a run that records no row)."""

    def __init__(self, nominal):
        super().__init__(nominal, good_updates=0)

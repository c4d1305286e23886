"""The package's one angle-wrapping convention, in plain Python (numpy arrays or floats):
compiled by ``kernels.attitude`` for the physics and the controller, and used as it is
where nothing may load the compiler (the figures' child process, ``sim.figures``)."""

from __future__ import annotations

import math


def wrap_angle(a):
    """An angle (rad; a float or an array) wrapped to (-pi, pi], the range of atan2."""
    return -((-a + math.pi) % (2.0 * math.pi) - math.pi)

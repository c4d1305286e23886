"""rotorpy itself (PyPI ``rotorpy`` 3.0, not a transcription) as the world model's anchor
(issue 21): its Hummingbird flown by its own ``Multirotor`` and by this plant configured as
that vehicle, the same rotor speed commands and constant wind, side by side
(tests/rotorpy_anchor.py; the long run and every integrator: benchmarks/bench_rotorpy.py)."""
from __future__ import annotations

import pytest

import rotorpy_anchor as anchor
from acms_fmu.model.plant import IntegratorSettings

pytestmark = pytest.mark.skipif(not anchor.rotorpy_available(),
                                reason="rotorpy is not installed (pip install rotorpy, or the bench extra)")

DURATION, STEP = 1.0, 0.01
SHORT = 0.6  # s: the step and 0.3 s of the sinusoids (rotorpy at rtol 1e-10 takes 2 s per flown s)
TIGHT = {"method": "RK45", "rtol": 1e-10, "atol": 1e-12}


def test_rotorpy_as_shipped_agrees_within_one_percent():
    """rotorpy with its own integrator settings (solve_ivp RK45, rtol 1e-3) against the plant
    as it runs (rk4 at 0.01 s): rotor speeds, thrust and body drag within the issue's 1 %
    (measured over 1 s: 2.9e-4, 4.0e-4, 1.8e-3), the trajectory within 4 mm and 4 mrad (measured
    1.1 mm, 1.0 mrad; what that is: rotorpy's RK45 at rtol 1e-3, as the next test shows, and the
    plant's rk4 at 0.01 s, benchmarks/bench_rotorpy.py)."""
    d = anchor.differences(anchor.fly_plant(DURATION, STEP, IntegratorSettings("rk4", max_step=STEP)),
                           anchor.fly_rotorpy(DURATION, STEP))
    assert d["speeds"] < 1e-2 and d["thrust"] < 1e-2 and d["drag"] < 1e-2 and d["force"] < 1e-2
    assert d["position"] < 4e-3 and d["attitude"] < 4e-3


def test_rotorpy_tight_agrees_to_integrator_precision():
    """Both integrating finely (rotorpy's RK45 at rtol 1e-10, the plant's rk4 at 1 ms) the two
    models are one: rotor speeds and thrust to 1e-9 (the rotor lag is solved exactly by both),
    body drag and body force to 1e-5, position to 1e-5 m over 0.6 s (measured 1.1e-7 drag, 3e-8 m; what remains
    is rk4's error and the 1e-9 kg arm this plant always carries)."""
    d = anchor.differences(anchor.fly_plant(SHORT, STEP, IntegratorSettings("rk4", max_step=1e-3)),
                           anchor.fly_rotorpy(SHORT, STEP, TIGHT))
    assert d["speeds"] < 1e-9 and d["thrust"] < 1e-9
    assert d["drag"] < 1e-5 and d["force"] < 1e-5
    assert d["position"] < 1e-5 and d["velocity"] < 1e-5 and d["attitude"] < 1e-5

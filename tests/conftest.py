import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings, strategies as st

sys.path.insert(0, str(Path(__file__).parent))

from acms_fmu import ACMSModel  # noqa: E402

settings.register_profile("acms", max_examples=30, deadline=None, derandomize=True)
settings.load_profile("acms")

# bending angles the checks must cover: exactly straight, nearly straight, ordinary, nearly pi
BENDING = st.one_of(st.just(0.0), st.just(1e-9), st.floats(1e-6, 1e-2), st.floats(0.01, 2.5), st.floats(3.0, 3.14159))


@st.composite
def states(draw):
    """(xi, xi_dot): random pose incl. large roll/pitch, random arm bending."""
    pos = [draw(st.floats(-5, 5)) for _ in range(3)]
    att = [draw(st.floats(-1.3, 1.3)), draw(st.floats(-1.3, 1.3)), draw(st.floats(-math.pi, math.pi))]
    theta = draw(BENDING)
    phi = draw(st.floats(-math.pi, math.pi))
    xi = np.array(pos + att + [theta * math.cos(phi), theta * math.sin(phi)])
    xi_dot = np.array([draw(st.floats(-2, 2)) for _ in range(8)])
    return xi, xi_dot


@pytest.fixture(scope="session")
def model():
    return ACMSModel()


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """The three FMUs and the SSP, built once per test session."""
    from acms_fmu.packaging.build import build_fmus

    d = tmp_path_factory.mktemp("fmus")
    build_fmus(d)
    return d


@pytest.fixture(scope="session")
def fmus3(fmus):
    """The FMI 3.0 FMUs and their SSP, built with the FMI 2.0 ones (fmus/fmi3)."""
    d = fmus / "fmi3"
    assert (d / "ACMSPlant.fmu").is_file(), "build_fmus wrote no FMI 3.0 FMUs (no C compiler?)"
    return d


# --- tiers -------------------------------------------------------------------------------
# `make check` runs the fast tier (-m "not slow and not px4 and not browser"); `make test`
# runs everything. A module is slow when its tests start processes, environments or real
# clocks that take tens of seconds (the durations `make test` prints say which).
SLOW_MODULES = {
    "test_packaging",
    "test_fmi_hosts",
    "test_fmu_c_host",
    "test_master_lifecycle",
    "test_mavproxy",
    "test_run_end",
    "test_outputs",
    "test_campaign",
    "test_autopilot",
    "test_watchdog",
    "test_plugins",
    "test_bridge_robustness",
    "test_bridge_fuzz",
    "test_tip_step",
    "test_modes_sim",
    "test_gcs_connect",
    "test_recorder_memory",
    "test_force_fmu",
}


#: modules that need PyPI (a fresh environment's pip install): `-m "not network"` runs the rest offline
NETWORK_MODULES = {"test_packaging"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.module.__name__.rpartition(".")[2]
        if module in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
        if module in NETWORK_MODULES:
            item.add_marker(pytest.mark.network)
        if module == "test_px4_sitl":
            item.add_marker(pytest.mark.px4)
        if "chromium" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.browser)

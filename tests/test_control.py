"""Closed-loop flights, shortened: the paper's two scenarios with the issue's bounds."""

import json

import numpy as np
import pytest

from acms_fmu.cli import main
from acms_fmu.sim.output import read_csv
from acms_fmu.studies.reproduce import UNCERTAIN
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import run_closed_loop

SHORT = ["duration=12"]  # 5 s transient + 7 s measured


def run(name, extra=()):
    return run_closed_loop(load_scenario(name, SHORT + list(extra)), progress=False)


def assert_tracks(m, scale=1.0):
    assert max(m["position_rms_m"]) <= 0.05 * scale, m["position_rms_m"]
    assert max(m["position_max_m"]) <= 0.1 * scale, m["position_max_m"]
    assert max(m["attitude_rms_rad"]) <= 0.01 * scale, m["attitude_rms_rad"]
    assert max(m["arm_rms_rad"]) <= 0.05 * scale, m["arm_rms_rad"]
    lo, hi = m["thrust_range_n"]
    assert 0.0 <= lo and hi <= m["thrust_limit_n"]
    lo, hi = m["thrust_range_window_n"]
    assert 0.0 < lo and hi < m["thrust_limit_n"]  # no saturation once the transient is over
    assert m["tension_range_n"][0] >= 0.0


@pytest.fixture(scope="module")
def nominal():
    return {name: run(name)[1] for name in ("helix", "infinity")}


@pytest.mark.parametrize("name", ["helix", "infinity"])
def test_nominal_flight_meets_the_bounds(nominal, name):
    assert_tracks(nominal[name])


def test_helix_uses_only_tendons_1_and_2(nominal):
    """Table 2 of the paper: q2 = pi/4 lies between tendons 1 and 2."""
    assert nominal["helix"]["tendons_active"] == [True, True, False]


def test_infinity_uses_all_three_tendons_in_turn(nominal):
    rec, _ = run("infinity")
    tab = rec.table()
    w = tab["t"] >= 5.0
    tensions = np.column_stack([tab[f"tension_{i}"][w] for i in (1, 2, 3)])
    assert np.all(np.count_nonzero(tensions > 1e-9, axis=1) <= 2)  # two at a time
    assert nominal["infinity"]["tendons_active"] == [True, True, True]


@pytest.mark.parametrize("name", ["helix", "infinity"])
def test_robust_to_model_error_and_adaptation_pays(nominal, name):
    _, robust = run(name, UNCERTAIN)
    assert_tracks(robust)  # within the nominal bounds, so within twice them
    _, fixed = run(name, UNCERTAIN + ["controller.adaptation=false"])
    # without adaptation the 20 % mass error leaves a steady altitude error
    assert fixed["position_rms_m"][2] > 10 * robust["position_rms_m"][2]
    assert fixed["position_rms_m"][2] > 0.02
    assert fixed["arm_rms_rad"][0] > 5 * robust["arm_rms_rad"][0]


def test_paper_table2_rule_also_flies_the_helix():
    _, m = run("helix", ["controller.tendon_rule=table2"])
    assert_tracks(m)
    assert m["tendons_active"] == [True, True, False]


def test_adaptation_is_bounded_and_frozen_in_saturation():
    rec, m = run("helix", UNCERTAIN + ["controller.delta_max=[0.5, 0.5, 0.5, 0.1, 0.1, 0.1, 0.01, 0.01]"])
    tab = rec.table()
    delta = np.column_stack([tab[f"delta_{n}"] for n in ("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy")])
    assert np.all(np.abs(delta) <= np.array([0.5, 0.5, 0.5, 0.1, 0.1, 0.1, 0.01, 0.01]) + 1e-12)
    sat = tab["thrust_saturated"] > 0
    assert sat.any()  # the initial transient saturates the rotors
    k = np.flatnonzero(sat[:-1])
    np.testing.assert_array_equal(delta[k + 1, 0:6], delta[k, 0:6])


def test_cli_simulate_writes_the_outputs(tmp_path, capsys):
    assert (
        main(
            [
                "simulate",
                "helix",
                "--duration",
                "6",
                "--out",
                str(tmp_path),
                "--quiet",
                "--set",
                "uncertainty.uav_mass_scale=1.1",
            ]
        )
        == 0
    )
    assert "position RMS" in capsys.readouterr().out
    cols = read_csv(tmp_path / "timeseries.csv")
    for c in [
        "t",
        "x",
        "y",
        "z",
        "roll",
        "pitch",
        "yaw",
        "q1",
        "q2",
        "x_ref",
        "q1_ref",
        "q2_ref",
        "tip_x",
        "tip_y",
        "tip_z",
        "thrust_1",
        "thrust_8",
        "tension_1",
        "tension_3",
        "delta_z",
    ]:
        assert c in cols, c
    assert len(cols["t"]) == 601
    m = json.loads((tmp_path / "metrics.json").read_text())
    for key in (
        "position_rms_m",
        "position_max_m",
        "attitude_rms_rad",
        "arm_rms_rad",
        "thrust_range_n",
        "tension_range_n",
        "thrust_saturation_time_s",
        "wall_time_s",
        "realtime_factor",
    ):
        assert key in m
    assert len(m["position_rms_m"]) == 3 and len(m["arm_rms_rad"]) == 2
    for png in ("path3d", "states", "errors", "thrusts", "tensions"):
        assert (tmp_path / f"{png}.png").read_bytes()[:4] == b"\x89PNG"


def test_bad_settings_are_refused_by_name(capsys):
    assert main(["simulate", "helix", "--set", "controller.tendon_rule=random", "--quiet"]) == 2
    assert "controller.tendon_rule" in capsys.readouterr().err
    assert main(["simulate", "helix", "--set", "uncertainty.mass=2", "--quiet"]) == 2
    assert "uncertainty" in capsys.readouterr().err
    assert main(["simulate", "nowhere.toml", "--quiet"]) == 1


@pytest.mark.parametrize("seed", range(8))
def test_model_terms_of_eq39_equal_the_model_matrices(seed):
    # model_force computes B xr_ddot + C xr_dot + G + D xr_dot without forming B or C;
    # compare with the model's own mass_matrix, coriolis_matrix, gravity_vector, damping
    from acms_fmu.control.asmc_kernels import model_force
    from acms_fmu.model.dynamics import ACMSModel

    model = ACMSModel()
    rng = np.random.default_rng(seed)
    xi = np.concatenate([rng.normal(size=3), rng.uniform(-1.2, 1.2, 3), rng.uniform(-2, 2, 2)])
    if seed == 0:
        xi[6:8] = 0.0  # straight arm
    xi_dot, xr_dot, xr_ddot = rng.normal(size=8), rng.normal(size=8), rng.normal(size=8)
    expected = (
        model.mass_matrix(xi) @ xr_ddot
        + model.coriolis_matrix(xi, xi_dot) @ xr_dot
        + model.gravity_vector(xi)
        + model.damping_force(xr_dot)
    )
    got = model_force(xi, xi_dot, xr_dot, xr_ddot, model.constants)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_warm_up_leaves_the_adaptation_estimate_alone():
    from acms_fmu.control.asmc import AdaptiveSlidingModeController

    ctrl = AdaptiveSlidingModeController()
    ctrl.delta = np.linspace(-0.05, 0.05, 8)
    before = ctrl.delta.copy()
    ctrl.warm_up()
    np.testing.assert_array_equal(ctrl.delta, before)


def test_a_run_shorter_than_the_transient_reports_the_whole_run():
    _, m = run_closed_loop(load_scenario("helix", ["duration=1"]), progress=False)
    assert m["window_s"] == [0.0, 1.0]
    assert all(np.isfinite(m["position_rms_m"])) and max(m["position_max_m"]) > 0

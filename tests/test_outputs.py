"""Outputs describe themselves (issue 11, item 14): the resolved scenario and the version
beside the results, figures titled with the run, errors after the transient visible, q2
unwrapped, the 3-D path to scale, and a cold start that says it compiles."""

import io
import json

import numpy as np
import pytest
from PIL import Image

from acms_fmu import ACMSParams
from acms_fmu.cli import main
from acms_fmu.sim.output import compiling_notice, package_version
from acms_fmu.sim.figures import figures
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import run_closed_loop

SETS = [
    "--set",
    "uncertainty.uav_mass_scale=1.2",
    "--set",
    "controller.adaptation=false",
    "--set",
    "plant.arm.length=0.55",
]


def _title(png) -> str:
    return Image.open(png).text.get("Title", "")


def test_resolved_scenario_and_version_beside_the_results(tmp_path, capsys):
    out = tmp_path / "heavy"
    assert main(["simulate", "helix", "--duration", "0.2", "--out", str(out), "--quiet"] + SETS) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["acms_version"] == package_version() and m["status"] == "completed"
    text = (out / "scenario.toml").read_text()
    assert f"acms {package_version()}" in text.splitlines()[0]
    again = load_scenario(str(out / "scenario.toml"))  # runs as it ran
    expected = load_scenario("helix", ["duration=0.2"] + SETS[1::2])
    assert again.resolved() == expected.resolved()
    assert again.gains.adaptation is False and again.plant.arm.length == 0.55
    # every figure is titled with the run and what was changed
    for name in ("path3d", "states", "errors", "thrusts", "tensions"):
        title = _title(out / f"{name}.png")
        assert title.startswith("heavy (helix)") and "controller.adaptation=false" in title, (name, title)


def test_reproduce_titles_name_each_run(tmp_path, capsys):
    params = tmp_path / "long-arm.toml"
    params.write_text("[arm]\nlength = 0.6\n")
    assert main(["reproduce", "--duration", "0.05", "--out", str(tmp_path), "--quiet", "--params", str(params)]) == 0
    for run in ("helix-nominal", "infinity-uncertain-no-adaptation"):  # --params reaches every run
        assert load_scenario(str(tmp_path / run / "scenario.toml")).plant.arm.length == 0.6
    assert load_scenario(str(tmp_path / "infinity-uncertain-no-adaptation" / "scenario.toml")).gains.adaptation is False
    assert _title(tmp_path / "helix-uncertain" / "errors.png").startswith("helix-uncertain: tracking errors")
    assert "controller.adaptation=false" in _title(tmp_path / "infinity-uncertain-no-adaptation" / "states.png")


def test_cosim_and_demo_write_version_and_settings(tmp_path, fmus, capsys):
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--duration",
                "0.05",
                "--out",
                str(tmp_path / "c"),
                "--quiet",
                "--set",
                "controller.adaptation=false",
            ]
        )
        == 0
    )
    assert json.loads((tmp_path / "c" / "metrics.json").read_text())["acms_version"] == package_version()
    assert load_scenario(str(tmp_path / "c" / "scenario.toml")).gains.adaptation is False
    assert "(FMUs)" in _title(tmp_path / "c" / "states.png")
    assert main(["demo", "--duration", "0.6", "--tension", "3", "--out", str(tmp_path / "d"), "--quiet"]) == 0
    m = json.loads((tmp_path / "d" / "metrics.json").read_text())
    assert (
        m["acms_version"] == package_version()
        and m["params"]["tendons"]["max_tension"] == ACMSParams().tendons.max_tension
    )
    assert "[arm]" in (tmp_path / "d" / "params.toml").read_text()
    assert "3 N" in _title(tmp_path / "d" / "openloop.png")


@pytest.fixture(scope="module")
def infinity_run():
    """20 s of the figure eight: q2 circles past 2 pi, the transient is 5 s."""
    rec, _ = run_closed_loop(load_scenario("infinity", ["duration=20"]), progress=False)
    return rec.table()


def test_error_figure_shows_the_errors_after_the_transient(infinity_run):
    tab = infinity_run
    fig = figures(tab, "run", transient=5.0)["errors"]
    axes = fig.axes
    assert len(axes) == 6
    top = [a for a in axes if a.get_yscale() == "linear"]
    bottom = [a for a in axes if a.get_yscale() == "log"]
    assert len(top) == 3 and len(bottom) == 3
    after = tab["t"] >= 5.0
    peak = np.max(np.abs(np.column_stack([tab[f"e_{n}"][after] for n in "xyz"])))
    assert top[0].get_ylim()[1] == pytest.approx(1.15 * peak)  # sized to the after-transient errors
    assert peak < 0.01 * np.max(np.abs(tab["e_x"]))  # which a whole-run scale would flatten
    for ax in axes:  # the transient window is marked
        spans = [p for p in ax.patches if p.get_label().startswith("transient")]
        assert spans and spans[0].get_x() == 0 and spans[0].get_width() == pytest.approx(5.0)


def test_q2_is_unwrapped(infinity_run):
    tab = infinity_run
    fig = figures(tab, "run", transient=5.0)["states"]
    ax = [a for a in fig.axes if a.get_ylabel() == "q2 [rad]"][0]
    for line in ax.get_lines():
        y = line.get_ydata()
        assert np.max(y) > 2 * np.pi and np.max(np.abs(np.diff(y[tab["t"][: len(y)] > 1.0]))) < 0.1


def test_path_axes_are_to_scale(infinity_run):
    tab = infinity_run
    ax = figures(tab, "run")["path3d"].axes[0]
    spans = np.array([np.diff(ax.get_xlim())[0], np.diff(ax.get_ylim())[0], np.diff(ax.get_zlim())[0]])
    box = np.asarray(ax.get_box_aspect())
    assert box / box[0] == pytest.approx(spans / spans[0], rel=1e-6)
    assert spans[0] == pytest.approx(5.0 + 0.0, rel=0.1)  # 2 x 2.5 m amplitude


def test_cold_start_says_it_compiles(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # an empty cache: a cold start
    err = io.StringIO()
    calls = []
    compiling_notice(lambda: calls.append(1), stream=err)
    assert calls == [1] and "compiling the model's kernels for this machine, about 70 s, once" in err.getvalue()
    assert err.getvalue().rstrip().endswith(" s")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "step.rk4_advance-1.py311.1.nbc").write_bytes(b"")  # what numba leaves
    err = io.StringIO()
    compiling_notice(lambda: calls.append(2), stream=err)
    assert calls == [1, 2] and err.getvalue() == ""  # once: a warm cache says nothing


def test_demo_says_it_compiles_before_it_builds_the_model(tmp_path, monkeypatch, capsys):
    # building the model compiles kernels: the notice (with its estimate) comes first; --quiet: no notice
    import sys

    from acms_fmu.sim import demo

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "empty"))  # kernels_cached(): a cold start
    real = demo.make_model

    def build(params):
        print("<building the model>", file=sys.stderr, flush=True)
        return real(params)

    monkeypatch.setattr(demo, "make_model", build)
    assert main(["demo", "--duration", "0.02", "--out", str(tmp_path / "d")]) == 0
    err = capsys.readouterr().err
    notice = "acms: compiling the model's kernels for this machine, about 30 s, once"
    assert notice in err and err.index(notice) < err.index("<building the model>"), err
    assert main(["demo", "--duration", "0.02", "--out", str(tmp_path / "q"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "<building the model>" in err and "compiling" not in err


def test_a_cold_start_puts_dots_while_it_compiles_and_returns_what_was_built(tmp_path, monkeypatch):
    import time

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    err = io.StringIO()
    built = compiling_notice(lambda: time.sleep(0.35) or "model", stream=err, tick=0.1)
    assert built == "model"
    text = err.getvalue()
    assert text.startswith("acms: compiling the model's kernels for this machine") and text.endswith(" s\n")
    assert 2 <= text.count(".", text.index("...") + 3) <= 4  # a dot per tick while it ran
    quiet = io.StringIO()
    assert compiling_notice(lambda: 7, stream=quiet, enabled=False) == 7 and quiet.getvalue() == ""

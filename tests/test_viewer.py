"""The 3-D replay (acms_fmu.viewer): its data against the model, and the page in a real
headless Chromium (the Debian package; .ci/run installs it as root)."""

import base64
import html
import json
import math
import re

import numpy as np
import pytest
from matplotlib.image import imread

from acms_fmu import ACMSModel
from acms_fmu.cli import main
from acms_fmu.model.kinematics import arm_section, rotation_matrix
from acms_fmu.sim.output import read_csv
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import simulate
from acms_fmu.sim.output import write_csv
from acms_fmu.viewer import (
    DISPLAY_RATE_HZ,
    MAX_FRAMES,
    REPLAY_NAME,
    arm_geometry,
    data_block,
    frame_rows,
    replay_data,
    replay_html,
    write_replay,
)
from acms_fmu.viewer.browser import find_chromium, page_dom, screenshot, viewer_state

TIP_TOLERANCE_M = 1e-3  # the bound; float32 storage gives about 1e-7 m
ATTITUDE_TOLERANCE_RAD = 1e-6
MAX_50S_REPLAY_BYTES = 3_000_000  # "reasonable" for the paper's 50 s runs, see docs/replay.md


def _run(tmp_path_factory, name, *sets):
    out = tmp_path_factory.mktemp(name)
    simulate(load_scenario("helix", list(sets)), out, progress=False)
    write_replay(out)
    return out


@pytest.fixture(scope="module")
def helix_run(tmp_path_factory):
    return _run(tmp_path_factory, "helix", "duration=3")


@pytest.fixture(scope="module")
def chromium():
    exe = find_chromium()
    if exe is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install chromium; .ci/run does it when run as root)")
    return exe


def _row(tab, t):
    k = int(np.argmin(np.abs(tab["t"] - t)))
    assert abs(tab["t"][k] - t) < 1e-9, "the viewer's frame is a row of the CSV"
    return k


def _wrapped(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _assert_state_matches_csv(run_dir, state):
    tab = read_csv(run_dir / "timeseries.csv")
    k = _row(tab, state["t"])
    tip = np.array([tab[f"tip_{a}"][k] for a in "xyz"])
    assert np.max(np.abs(np.array(state["tip"]) - tip)) < TIP_TOLERANCE_M
    rpy = np.array([tab[n][k] for n in ("roll", "pitch", "yaw")])
    assert np.max(np.abs(_wrapped(np.array(state["attitude_rpy"]) - rpy))) < ATTITUDE_TOLERANCE_RAD
    assert np.allclose(state["uav_position"], [tab[a][k] for a in "xyz"], rtol=0, atol=1e-9)


# --- the embedded data is the model's -----------------------------------------------


def test_arm_geometry_is_the_models_curve(model):
    """Backbone end + pose = the model's tip; tendons at offset r from the backbone."""
    p = model.params
    for theta in (0.0, 1e-9, 1.0, 3.1):
        xi = np.array([0.3, -0.2, 1.0, 0.2, -0.3, 1.1, theta * math.cos(0.7), theta * math.sin(0.7)])
        backbone, tendons = arm_geometry(p, xi[6], xi[7])
        assert backbone.shape == (p.arm.disk_count * 4 + 1, 3)
        world = xi[:3] + rotation_matrix(*xi[3:6]) @ backbone[-1]
        assert np.allclose(world, model.tip_position(xi), atol=1e-12)
        stations = backbone[::4]  # disks at s = j l / n, every 4th sample
        assert np.allclose(np.linalg.norm(tendons - stations[None], axis=2), p.tendons.offset)
        # the holes of one disk lie in the plane normal to the backbone's tangent
        for j in range(tendons.shape[1]):
            s = j / p.arm.disk_count
            tangent = arm_section(xi[6], xi[7], s, p.arm.length, p.arm.base_offset)[1]
            assert np.allclose((tendons[:, j] - stations[j]) @ tangent, 0.0, atol=1e-12)


def test_a_modal_arm_is_drawn_as_its_modal_chain():
    """With 3 curvature modes the replay draws the plant's backbone (its tip is the model's
    tip, the tendon holes sit at the offset from it), not mode 0 as one section; with the
    higher modes straight it is the one-section drawing."""
    from acms_fmu.model.modal_dynamics import ModalACMSModel
    from acms_fmu.model.params import ACMSParams

    p = ACMSParams().replace(**{"arm.modes": 3, "arm.routing": "disks"})
    modal = ModalACMSModel(p)
    xi = np.array([0.3, -0.2, 1.0, 0.2, -0.3, 1.1, 0.5, -0.2, 0.3, 0.1, -0.2, 0.05])
    backbone, tendons = arm_geometry(p, xi[6], xi[7], xi[8:], modal.arm)
    world = xi[:3] + rotation_matrix(*xi[3:6]) @ backbone[-1]
    assert np.allclose(world, modal.tip_position(xi), atol=1e-12)
    assert np.allclose(np.linalg.norm(tendons - backbone[::4][None], axis=2), p.tendons.offset)
    one = arm_geometry(p, xi[6], xi[7])
    straight = arm_geometry(p, xi[6], xi[7], np.zeros(4), modal.arm)
    assert all(np.allclose(a, b, atol=1e-12) for a, b in zip(one, straight))
    assert np.max(np.abs(backbone - one[0])) > 0.01  # the higher modes change the drawing


def test_frames_are_rows_at_the_display_rate():
    t = np.arange(0, 50.0 + 1e-9, 0.01)
    rows = frame_rows(t, DISPLAY_RATE_HZ)
    assert rows[0] == 0 and rows[-1] == t.size - 1
    assert abs(np.median(np.diff(t[rows])) - 1 / DISPLAY_RATE_HZ) < 0.01


def test_a_long_run_replays_as_a_time_lapse_of_at_most_max_frames():
    t = np.arange(0, 36_000.0 + 1e-9, 0.01)  # 10 h at 0.01 s
    rows = frame_rows(t, DISPLAY_RATE_HZ)
    assert rows[0] == 0 and rows[-1] == t.size - 1 and rows.size <= MAX_FRAMES + 1
    assert np.ptp(np.diff(rows)[:-1]) == 0  # a regular stride


def test_the_replay_of_a_long_run_reads_only_its_frames(helix_run, tmp_path, monkeypatch):
    """write_replay picks the frames from the time column, then parses only their rows: the
    page is the one built from the whole table."""
    import acms_fmu.viewer as viewer

    run = tmp_path / "long"
    run.mkdir()
    tab = read_csv(helix_run / "timeseries.csv")
    names = list(tab)
    n = 5 * len(tab["t"])
    rows = np.column_stack([np.resize(tab[k], n) for k in names])
    rows[:, 0] = np.arange(n) * 0.01
    write_csv(run / "timeseries.csv", names, rows)
    (run / "scenario.toml").write_text((helix_run / "scenario.toml").read_text())
    monkeypatch.setattr(viewer, "MAX_FRAMES", 200)
    parsed = []
    real = viewer.read_csv
    monkeypatch.setattr(viewer, "read_csv", lambda path, rows=None: parsed.append(len(rows)) or real(path, rows))
    page = write_replay(run).read_text()
    whole = {k: rows[:, i] for i, k in enumerate(names)}
    scenario = load_scenario(str(run / "scenario.toml"))
    assert page == replay_html(whole, scenario.plant, "long", description=scenario.description)
    assert parsed and parsed[0] <= 201 < n


def test_a_50_s_replay_stays_small(helix_run):
    """The paper's 50 s runs: size set by the frame count (display rate), not by the step."""
    tab = read_csv(helix_run / "timeseries.csv")
    n = int(round(50.0 / 0.01)) + 1
    long = {k: np.resize(v, n) for k, v in tab.items()}
    long["t"] = np.arange(n) * 0.01
    size = len(replay_html(long, ACMSModel().params, "50 s").encode())
    assert size < MAX_50S_REPLAY_BYTES, size


# --- in the browser ----------------------------------------------------------------


@pytest.mark.parametrize("t", [1.0, 2.5])
def test_viewer_state_matches_the_run(chromium, helix_run, t):
    state = viewer_state(helix_run / REPLAY_NAME, chromium=chromium, t=t)
    assert state["rendered"] and abs(state["t"] - t) < 1.0 / DISPLAY_RATE_HZ
    _assert_state_matches_csv(helix_run, state)


def _picture(path):
    return imread(path)[..., :3]


def test_scene_renders_and_moves(chromium, helix_run, tmp_path):
    a = _picture(screenshot(helix_run / REPLAY_NAME, tmp_path / "a.png", chromium=chromium, t=0.5))
    b = _picture(screenshot(helix_run / REPLAY_NAME, tmp_path / "b.png", chromium=chromium, t=2.5))
    scene_rows = slice(0, a.shape[0] * 2 // 3)  # above the controls and the plot
    for img in (a, b):
        colours = np.unique((img[scene_rows] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
        assert len(colours) > 200, "a blank or flat scene"
    assert np.mean(np.abs(a[scene_rows] - b[scene_rows])) > 1e-3, "the scene did not change between two times"


@pytest.mark.parametrize("q1", [0.0, 3.1], ids=["straight", "theta-near-pi"])
def test_extreme_bending_renders(chromium, tmp_path_factory, q1):
    run = _run(tmp_path_factory, f"q1-{q1}", "duration=0.5", f"trajectory.q1={q1}", f"initial.q1={q1}")
    state = viewer_state(run / REPLAY_NAME, chromium=chromium, png=run / "shot.png", t=0.5, camera="orbit")
    _assert_state_matches_csv(run, state)
    img = _picture(run / "shot.png")
    assert img.std() > 0.02


# --- the command line ----------------------------------------------------------------


def test_cli_view_writes_the_file(helix_run, tmp_path, capsys):
    out = tmp_path / "r.html"
    assert main(["view", str(helix_run), "--out", str(out)]) == 0
    page = out.read_text()
    own = page.split('<script id="three-src"')[0] + page.split("</script>", 2)[2]  # the page without three.js
    assert not re.search(r"\b(src|href)\s*=|fetch\(|XMLHttpRequest|WebSocket", own), "the page loads nothing"
    data = json.loads(page.split('<script id="replay-data" type="application/json">')[1].split("</script>")[0])
    assert data["frames"] == frame_rows(read_csv(helix_run / "timeseries.csv")["t"], DISPLAY_RATE_HZ).size
    assert str(out) in capsys.readouterr().out
    assert main(["view", str(tmp_path / "missing")]) == 1
    six_rotors = tmp_path / "six.toml"
    six_rotors.write_text("[rotors]\ncount = 6\n")
    assert main(["view", str(helix_run), "--out", str(out), "--params", str(six_rotors)]) == 1
    assert "8 rotor thrusts, the parameters 6 rotors" in capsys.readouterr().err


def test_cli_simulate_writes_the_replay_unless_told_not_to(tmp_path, capsys):
    assert main(["simulate", "helix", "--duration", "0.2", "--out", str(tmp_path / "on"), "--quiet"]) == 0
    assert f"wrote {tmp_path / 'on' / REPLAY_NAME}" in capsys.readouterr().out
    assert (
        main(["simulate", "helix", "--duration", "0.2", "--out", str(tmp_path / "off"), "--quiet", "--no-replay"]) == 0
    )
    assert not (tmp_path / "off" / REPLAY_NAME).exists() and (tmp_path / "off" / "timeseries.csv").is_file()


def test_acms_view_takes_the_geometry_the_run_used(tmp_path):
    # the run's scenario.toml (after --set) gives the arm length; no --params needed
    run = tmp_path / "long-arm"
    assert (
        main(
            [
                "simulate",
                "helix",
                "--duration",
                "0.2",
                "--out",
                str(run),
                "--quiet",
                "--no-replay",
                "--set",
                "plant.arm.length=0.7",
            ]
        )
        == 0
    )
    assert main(["view", str(run), "--out", str(tmp_path / "r.html")]) == 0
    page = (tmp_path / "r.html").read_text()
    data = json.loads(page.split('<script id="replay-data" type="application/json">')[1].split("</script>")[0])
    assert data["arm"]["length"] == pytest.approx(0.7)


# --- hostile input: names, descriptions and numbers from files ----------------------------

#: a run folder's name (no "/": a name) and a scenario's description that would run script
#: if the page put them in as markup; each payload marks <body> with data-pwned
HOSTILE_NAME = "<img src=x onerror=document.body.dataset.pwned=1>"
HOSTILE_DESCRIPTION = (
    "</script><script>document.body.dataset.pwned=2</script> <!--<script> "
    '<img src=x onerror="document.body.dataset.pwned=3"> & {{REPLAY_DATA}} {{TITLE}}'
)
_PWNED = re.compile(r"<body[^>]*data-pwned", re.I)


def _element_text(dom, element_id):
    found = re.search(rf'id="{element_id}"[^>]*>(.*?)</', dom, re.S)
    assert found, f"no element {element_id} in the page"
    return html.unescape(found.group(1))


def test_data_in_the_page_cannot_end_its_script_element():
    block = data_block({"title": HOSTILE_NAME, "description": HOSTILE_DESCRIPTION})
    assert not re.search(r"[<>&]", block)  # no </script>, no <!-- (the script element's escaped states)
    assert json.loads(block) == {"title": HOSTILE_NAME, "description": HOSTILE_DESCRIPTION}


def test_hostile_folder_name_and_description_show_as_text(chromium, tmp_path):
    """acms simulate --out <a folder named as markup> with a description of markup: the
    page shows both literally and runs none of it."""
    run = tmp_path / HOSTILE_NAME
    assert (
        main(
            [
                "simulate",
                "helix",
                "--duration",
                "0.2",
                "--out",
                str(run),
                "--quiet",
                "--set",
                f"description={json.dumps(HOSTILE_DESCRIPTION)}",
            ]
        )
        == 0
    )
    page = (run / REPLAY_NAME).read_text()
    assert page.count("</script>") == 3  # three.js, the data, the page's script: nothing ended early
    dom = page_dom(run / REPLAY_NAME, chromium=chromium, t=0.1)
    assert not _PWNED.search(dom), "the page ran script from the folder name or the description"
    assert _element_text(dom, "run-title") == HOSTILE_NAME
    assert _element_text(dom, "run-description") == HOSTILE_DESCRIPTION
    assert html.unescape(re.search(r"<title>(.*?)</title>", dom, re.S).group(1)) == HOSTILE_NAME
    assert viewer_state(run / REPLAY_NAME, dom=dom)["rendered"]


def test_the_pages_policy_blocks_injected_handlers_and_scripts(chromium, helix_run, tmp_path):
    """Markup that got into the page anyway (as if an escape were missing): its inline
    handler and inline script do not run, and the page's own script still does."""
    page = (helix_run / REPLAY_NAME).read_text()
    injected = (
        "<img src=x onerror=\"document.body.dataset.pwned='handler'\">"
        '<script>document.body.dataset.pwned="script"</script>'
    )
    assert page.count("<body>") == 1
    path = tmp_path / "injected.html"
    path.write_text(page.replace("<body>", "<body>" + injected), encoding="utf-8")
    dom = page_dom(path, chromium=chromium, t=1.0)
    assert not _PWNED.search(dom), "an injected inline handler or script ran"
    assert viewer_state(path, dom=dom)["rendered"]


def _with_gaps(helix_run, tmp_path):
    """The helix run with non-finite rows: 1.0 <= t < 1.5 s the vehicle's values NaN, an
    infinite tension at 2.0 s, the tip NaN from 2.2 s to 2.4 s."""
    tab = read_csv(helix_run / "timeseries.csv")
    names = list(tab)
    rows = np.column_stack([tab[n] for n in names])
    t = tab["t"]
    vehicle = [i for i, n in enumerate(names) if n in ("x", "roll", "ux", "uy", "thrust_3", "e_x")]
    rows[np.ix_((t >= 1.0) & (t < 1.5), vehicle)] = np.nan
    rows[np.argmin(np.abs(t - 2.0)), names.index("tension_2")] = np.inf
    rows[np.ix_((t >= 2.2) & (t < 2.4), [names.index("tip_x")])] = np.nan
    run = tmp_path / "gaps"
    run.mkdir()
    write_csv(run / "timeseries.csv", names, rows)
    (run / "scenario.toml").write_text((helix_run / "scenario.toml").read_text())
    return run


def test_non_finite_rows_are_gaps_not_nan_geometry(helix_run, tmp_path):
    run = _with_gaps(helix_run, tmp_path)
    tab = read_csv(run / "timeseries.csv")
    data = replay_data(tab, load_scenario(str(run / "scenario.toml")).plant)
    decode = lambda kind, dtype: np.frombuffer(base64.b64decode(data[kind]), dtype=dtype)
    valid = decode("valid", np.uint8).astype(bool)
    t = np.frombuffer(base64.b64decode(data["float64"]["t"]), dtype="<f8")
    assert not valid[(t >= 1.0) & (t < 1.5)].any() and valid[t < 1.0].all() and valid[t > 2.1].all()
    for name in ("backbone", "tendons", "thrust", "tension"):  # what three.js draws the vehicle from
        assert np.isfinite(np.frombuffer(base64.b64decode(data["float32"][name]), "<f4")).all(), name
    assert np.isfinite(np.frombuffer(base64.b64decode(data["float64"]["pose"]), "<f8")).all()


@pytest.mark.parametrize("t", [1.2, 2.3, 2.9])
def test_non_finite_rows_render_without_errors(chromium, helix_run, tmp_path, t):
    """In a gap the vehicle is hidden; elsewhere it is drawn where the CSV says, and the
    page reports no error (three.js's NaN complaints included)."""
    run = _with_gaps(helix_run, tmp_path)
    write_replay(run)
    state = viewer_state(run / REPLAY_NAME, chromium=chromium, t=t)
    assert state["rendered"] and state["vehicle_shown"] == (not 1.0 <= t < 1.5)
    if t > 2.5:  # (at 2.3 s the CSV's tip is NaN; the vehicle is drawn from its pose and curvature)
        _assert_state_matches_csv(run, state)


def test_the_wind_is_an_arrow_at_the_vehicle(chromium, tmp_path):
    """A run with wind records it (wind_x, wind_y, wind_z: the wind held over each step) and
    the page draws it as an arrow above the vehicle, downwind, its length the speed times
    WIND_ARROW_PER_MS; a calm run has neither the columns nor the arrow."""
    out = tmp_path / "gust"
    simulate(load_scenario("hover-gust", ["duration=7"]), out, progress=False)
    write_replay(out)
    tab = read_csv(out / "timeseries.csv")
    k = _row(tab, 6.0)  # the gust's peak: 4 m/s north across the 2 m/s east
    wind = np.array([tab[f"wind_{a}"][k] for a in "xyz"])
    np.testing.assert_allclose(wind, [2.0, 4.0, 0.0], atol=1e-12)
    state = viewer_state(out / REPLAY_NAME, chromium=chromium, t=6.0)
    arrow = state["wind_arrow"]
    height = float(re.search(r"WIND_ARROW_HEIGHT = ([0-9.]+)", (out / REPLAY_NAME).read_text()).group(1))
    np.testing.assert_allclose(arrow["origin"], np.add(state["uav_position"], [0, 0, height]), atol=1e-6)
    np.testing.assert_allclose(arrow["direction"], wind / np.linalg.norm(wind), atol=1e-6)
    per_ms = float(re.search(r"WIND_ARROW_PER_MS = ([0-9.]+)", (out / REPLAY_NAME).read_text()).group(1))
    assert arrow["length"] == pytest.approx(per_ms * np.linalg.norm(wind), rel=1e-5)
    calm = tmp_path / "calm"
    simulate(load_scenario("helix", ["duration=0.5"]), calm, progress=False)
    write_replay(calm)
    assert "wind_x" not in read_csv(calm / "timeseries.csv")
    assert viewer_state(calm / REPLAY_NAME, chromium=chromium, t=0.5)["wind_arrow"] is None


#: a short helix with a grasp at 0.5 s and one surface of each kind, clear of the flight (no
#: contact in the run itself: the test writes the contact force into its CSV)
CONTACT_SETS = [
    "duration=1",
    "events=[{at = 0.5, grasp = 0.05}]",
    'world.surfaces=[{kind = "plane", center = [0.0, 0.0, -2.0], normal = [0.0, 0.6, 0.8]}, '
    '{kind = "box", center = [1.5, -0.5, 0.4], size = [0.4, 0.3, 0.8]}, '
    '{kind = "cylinder", center = [-1.0, 1.0, 1.0], axis = [1.0, 1.0, 0.0], radius = 0.05, length = 1.2}]',
]


def _rotated(quaternion, v):
    """v turned by three.js's quaternion [x, y, z, w]."""
    q, w = np.asarray(quaternion[:3]), quaternion[3]
    return v + 2 * w * np.cross(q, v) + 2 * np.cross(q, np.cross(q, v))


def _page_constant(page, name):
    return float(re.search(rf"{name} = ([0-9.]+)", page).group(1))


def test_the_contact_surfaces_force_and_payload_are_drawn(chromium, tmp_path):
    """The scenario's surfaces stand in the scene at their pose and size, see-through; the
    recorded contact force is an arrow from the tip along it, CONTACT_ARROW_PER_N long per N,
    hidden where the force is 0; the grasped payload is a ball around the tip from its grasp on."""
    from acms_fmu.viewer import PAYLOAD_DENSITY, PLANE_PATCH_M

    out = tmp_path / "contact"
    simulate(load_scenario("helix", CONTACT_SETS), out, progress=False)
    tab = read_csv(out / "timeseries.csv")
    names = list(tab)
    rows = np.column_stack([tab[n] for n in names])
    t = tab["t"]
    force = np.where((t >= 0.4)[:, None], np.column_stack([0.5 + t, -0.3 * t, 1.2 - t]), 0.0)  # N: none before 0.4 s
    for i, a in enumerate("xyz"):
        rows[:, names.index(f"contact_f{a}")] = force[:, i]
    write_csv(out / "timeseries.csv", names, rows)
    page = write_replay(out).read_text()
    later = viewer_state(out / REPLAY_NAME, chromium=chromium, t=0.8)
    k = _row(tab, later["t"])
    f = force[k]
    arrow = later["contact_arrow"]
    np.testing.assert_allclose(arrow["origin"], later["tip"], atol=1e-9)
    np.testing.assert_allclose(arrow["direction"], f / np.linalg.norm(f), atol=1e-6)
    assert arrow["length"] == pytest.approx(_page_constant(page, "CONTACT_ARROW_PER_N") * np.linalg.norm(f), rel=1e-5)
    radius = _page_constant(page, "TIP_RADIUS") + (3 * 0.05 / (4 * math.pi * PAYLOAD_DENSITY)) ** (1 / 3)
    assert later["payload"]["radius"] == pytest.approx(radius, rel=1e-6)
    np.testing.assert_allclose(later["payload"]["position"], later["tip"], atol=1e-9)
    plane, box, cylinder = later["surfaces"]
    assert [s["kind"] for s in later["surfaces"]] == ["plane", "box", "cylinder"]
    assert all(0 < s["opacity"] < 1 for s in later["surfaces"])
    normal = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(_rotated(plane["quaternion"], np.array([0, 0, 1.0])), normal, atol=1e-6)
    assert abs(normal @ (np.array(plane["position"]) - [0.0, 0.0, -2.0])) < 1e-9  # on the plane
    assert plane["geometry"]["width"] == plane["geometry"]["height"] == PLANE_PATCH_M
    assert [box["geometry"][k] for k in ("width", "height", "depth")] == [0.4, 0.3, 0.8]
    np.testing.assert_allclose(box["position"], [1.5, -0.5, 0.4], atol=1e-12)
    assert box["quaternion"] == [0, 0, 0, 1]  # axis-aligned
    assert cylinder["geometry"]["radiusTop"] == cylinder["geometry"]["radiusBottom"] == 0.05
    assert cylinder["geometry"]["height"] == 1.2
    np.testing.assert_allclose(cylinder["position"], [-1.0, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(
        _rotated(cylinder["quaternion"], np.array([0, 1.0, 0])), np.array([1.0, 1.0, 0.0]) / math.sqrt(2), atol=1e-6
    )
    early = viewer_state(out / REPLAY_NAME, chromium=chromium, t=0.3)  # no force, no payload yet
    assert early["vehicle_shown"] and early["contact_arrow"] is None and early["payload"] is None
    assert len(early["surfaces"]) == 3

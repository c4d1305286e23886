"""3-D replay of a run in one self-contained HTML file (``acms view``).
May import sim, model, names and validation.

An adapter: it reads a run's ``timeseries.csv``, evaluates the model's own kinematics
(:func:`acms_fmu.kinematics.arm_section`, :func:`~acms_fmu.kinematics.section_rotation`,
the rotor geometry of :mod:`acms_fmu.actuation`) at the display rate, and embeds the
result with the vendored three.js into ``replay.html``. The page draws what Python
computed (the backbone sampled along s, the disks, the tendons through them); it only
places the arm with the UAV's pose, so what it shows is the model's curve, not a
re-implementation of it.

Embedded arrays are little-endian base64: poses and times in float64 (the attitude
check needs 1e-6 rad), everything else in float32 (0.1 micrometre at 1 m).

Everything from a file (the run's folder name as the title, its scenario's description,
the CSV's numbers) reaches the page as JSON in a data block with ``<``, ``>`` and ``&``
escaped, so that no string can end the element or start markup, and the page writes it
with ``textContent`` only. Its Content-Security-Policy lets only its own script (by
hash) and the three.js it imports from a ``blob:`` URL run: an inline handler or script
that got in anyway does not run. A row whose vehicle values (pose, curvatures, thrusts,
tensions) are not finite is a frame without a vehicle, and the paths and the plot have a
gap there; no NaN reaches three.js.

A run with contact surfaces (``plant.contact.surfaces``, a scenario's ``[[world.surfaces]]``)
shows them at their pose and size, semi-transparent (a plane as a square patch of
:data:`PLANE_PATCH_M` around the flight), and the recorded contact force on the tip
(``contact_fx``, ``contact_fy``, ``contact_fz``) as an arrow at the tip; a run with grasp
events (``[[events]]``) shows the payload at the tip while it is carried.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import re
import webbrowser
from importlib import resources
from pathlib import Path

import numpy as np

from ..model.rotor_geometry import rotor_axes, rotor_positions
from ..model.kinematics import arm_section, section_rotation
from ..sim.output import read_csv, read_csv_column, write_text
from ..model.params import ACMSParams
from ..names import COORDINATE_NAMES, higher_mode_names

__all__ = [
    "DISPLAY_RATE_HZ",
    "MAX_FRAMES",
    "PAYLOAD_DENSITY",
    "PLANE_PATCH_M",
    "REPLAY_NAME",
    "arm_geometry",
    "content_security_policy",
    "data_block",
    "frame_rows",
    "payload_at_frames",
    "replay_data",
    "replay_html",
    "run_scenario",
    "surface_data",
    "write_replay",
]

#: frames per second of simulated time kept in the file (a browser animates at about 60)
DISPLAY_RATE_HZ = 30.0
#: frames at most in a page (20 min of simulated time at DISPLAY_RATE_HZ; about 25 MB of
#: page): a longer run replays as a time lapse
MAX_FRAMES = 36_000
#: backbone samples per disk spacing: 33 points for 8 disks, under 6 degrees of bending
#: per segment even at theta = pi
SAMPLES_PER_DISK = 4
#: backbone samples of an arm without disks
SAMPLES_WITHOUT_DISKS = 33
#: R0 = diag(1, -1, -1) maps F_q to the base section's frame (kinematics.py); R_s R0 is
#: the rotation that carries F_q's directions along the arm
BASE_SECTION = np.diag([1.0, -1.0, -1.0])
REPLAY_NAME = "replay.html"


def _b64(a: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<")).tobytes()).decode()


#: the vehicle's columns besides the rotors' thrusts and higher modes: a row with any of them
#: not finite has no vehicle to draw
VEHICLE_COLUMNS = (*COORDINATE_NAMES, "tension_1", "tension_2", "tension_3")
#: a windy run's wind at the vehicle (world ENU, m/s), as sim.report records it
WIND_COLUMNS = ("wind_x", "wind_y", "wind_z")
#: the tip's contact force on it (world, N), as sim.report records it for a plant with surfaces
CONTACT_FORCE_COLUMNS = ("contact_fx", "contact_fy", "contact_fz")
#: edge of the square a plane is drawn as (m), centred where the flight is nearest to it
PLANE_PATCH_M = 3.0
#: a carried payload is drawn as a sphere of its mass at this density (kg/m^3, water's):
#: 50 g has a radius of 23 mm
PAYLOAD_DENSITY = 1000.0


def frame_rows(t: np.ndarray, rate_hz: float | None) -> np.ndarray:
    """Indices of the rows kept at rate_hz (s^-1), at most about :data:`MAX_FRAMES` of them
    (a longer run replays as a time lapse): a regular stride, plus the last row. None:
    every row (a table of frames already chosen)."""
    if rate_hz is None:
        return np.arange(t.size)
    step = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    stride = max(1, int(round(1.0 / (rate_hz * step))), -(-t.size // MAX_FRAMES))
    rows = np.arange(0, t.size, stride)
    return rows if rows[-1] == t.size - 1 else np.append(rows, t.size - 1)


def arm_geometry(params: ACMSParams, ux: float, uy: float, higher=(), modal_arm=None) -> tuple[np.ndarray, np.ndarray]:
    """Backbone samples (S, 3) and tendon points (3, D + 1, 3) in F_q (m).

    Backbone at s = j l / (S - 1); tendon i at the base and at each disk, offset r along
    the F_q direction beta_i carried by the section rotation (where it passes the disk).
    With more curvature modes (``higher``: ux1, uy1, ...) the arm's shape is the modal
    chain's (``modal_arm``, the plant's ``ModalArm``), not one section.
    """
    arm, tendons = params.arm, params.tendons
    samples = arm.disk_count * SAMPLES_PER_DISK + 1 if arm.disk_count else SAMPLES_WITHOUT_DISKS
    stations = np.arange(arm.disk_count + 1) / max(arm.disk_count, 1)
    beta = np.radians(np.asarray(tendons.angles_deg, dtype=float))
    holes = tendons.offset * np.column_stack([np.cos(beta), np.sin(beta), np.zeros(3)])  # (3, 3) in F_q
    routed = np.empty((3, stations.size, 3))
    if len(higher):
        q = np.r_[ux, uy, higher]
        backbone = modal_arm.frames(q, np.linspace(0.0, arm.length, samples))[0]
        points, rotations = modal_arm.frames(q, stations * arm.length)[0:2]
        for j in range(stations.size):
            routed[:, j] = points[j] + holes @ (rotations[j] @ BASE_SECTION).T  # as below: relative to the base
        return backbone, routed
    backbone = np.array(
        [arm_section(ux, uy, s, arm.length, arm.base_offset)[0] for s in np.linspace(0.0, 1.0, samples)]
    )
    for j, s in enumerate(stations):
        p = arm_section(ux, uy, s, arm.length, arm.base_offset)[0]
        routed[:, j] = p + holes @ (section_rotation(ux, uy, s) @ BASE_SECTION).T
    return backbone, routed


def surface_data(params: ACMSParams) -> list[dict]:
    """The contact surfaces as the page draws them (``params.Surface``'s fields, SI units, world
    ENU; the directions made unit): planes, axis-aligned boxes, cylinders."""
    unit = lambda v: (np.asarray(v, dtype=float) / np.linalg.norm(v)).tolist()
    return [
        {
            "kind": s.kind,
            "center": [float(x) for x in s.center],
            "normal": unit(s.normal),
            "size": [float(x) for x in s.size],
            "axis": unit(s.axis),
            "radius": float(s.radius),
            "length": float(s.length),
        }
        for s in params.contact.surfaces
    ]


def payload_at_frames(t: np.ndarray, grasps) -> np.ndarray:
    """The payload (kg) the tip carries at each time t (s): grasps are (time s, mass kg) in
    time order, each from its time on (``Scenario.events``: from the step at that time);
    0 before the first and after a release."""
    mass = np.zeros(np.shape(t))
    for at, m in grasps:
        mass[np.asarray(t) >= at - 1e-9] = m
    return mass


def replay_data(
    tab: dict[str, np.ndarray],
    params: ACMSParams,
    title: str = "",
    rate_hz: float | None = DISPLAY_RATE_HZ,
    description: str = "",
    grasps=(),
) -> dict:
    """What the page replays: the rows at rate_hz (:func:`frame_rows`), the arm's geometry at each, and the
    vehicle (``valid``: 1 where it has finite values; rows without a finite time are left
    out, as they have no place on the time axis). With contact surfaces, the surfaces and
    the recorded contact force; with ``grasps`` ((time s, mass kg), ...: the scenario's
    events), the payload carried at each frame (:func:`payload_at_frames`)."""
    n_rotors = params.rotors.count
    recorded = sum(1 for name in tab if name.startswith("thrust_") and name[7:].isdigit())
    if recorded != n_rotors:
        raise ValueError(
            f"the run has {recorded} rotor thrusts, the parameters {n_rotors} rotors: "
            "give the run's parameters (acms view --params)"
        )
    timed = np.isfinite(tab["t"])
    if not timed.any():
        raise ValueError("the run has no row with a finite time t")
    tab = {k: np.atleast_1d(v)[timed] for k, v in tab.items()}
    rows = frame_rows(tab["t"], rate_hz)
    higher = higher_mode_names(params.arm.modes)  # the run's CSV columns
    missing = [n for n in higher if n not in tab]
    if missing:
        raise ValueError(
            f"the run has no columns {', '.join(missing)} for arm.modes = {params.arm.modes}: "
            "give the run's parameters (acms view --params)"
        )
    if f"ux{params.arm.modes}" in tab:  # a modal run drawn with parameters of fewer modes
        raise ValueError(
            f"the run has curvature modes beyond arm.modes = {params.arm.modes} (column "
            f"ux{params.arm.modes}): give the run's parameters (acms view --params)"
        )
    modal_arm = None
    if higher:  # the arm's shape from the plant's modal chain (imported only for it)
        from ..model.modal_dynamics import ModalACMSModel

        modal_arm = ModalACMSModel(params).arm
    thrusts = [f"thrust_{i}" for i in range(1, n_rotors + 1)]
    valid = np.all([np.isfinite(tab[n][rows]) for n in (*VEHICLE_COLUMNS, *thrusts, *higher)], axis=0)
    nothing = [np.zeros_like(g) for g in arm_geometry(params, 0.0, 0.0, np.zeros(len(higher)), modal_arm)]
    geometry = [
        arm_geometry(params, tab["ux"][k], tab["uy"][k], [tab[n][k] for n in higher], modal_arm) if ok else nothing
        for k, ok in zip(rows, valid)
    ]
    backbone = np.stack([g[0] for g in geometry])
    tendons = np.stack([g[1] for g in geometry])
    pick = lambda *names: np.column_stack([tab[n][rows] for n in names])
    vehicle = lambda a: np.where(valid[:, None], a, 0.0)  # (frames, k): zeros where no vehicle, no NaN
    e_pos = np.linalg.norm(pick("e_x", "e_y", "e_z"), axis=1)
    theta = np.hypot(tab["ux"][rows], tab["uy"][rows])
    extra = {}  # the float32 arrays of a run with wind, contact or payload
    if all(n in tab for n in WIND_COLUMNS):  # a run with wind (sim.report.WIND_COLUMNS): its arrow
        w = pick(*WIND_COLUMNS)
        extra["wind"] = _b64(np.where(np.isfinite(w), w, 0.0), np.float32)
    if all(n in tab for n in CONTACT_FORCE_COLUMNS):  # a run with surfaces: the force on the tip (0: no arrow)
        f = pick(*CONTACT_FORCE_COLUMNS)
        extra["contact_force"] = _b64(vehicle(np.where(np.isfinite(f), f, 0.0)), np.float32)
    if len(grasps):
        extra["payload"] = _b64(np.where(valid, payload_at_frames(tab["t"][rows], grasps), 0.0), np.float32)
    return {
        "title": title,
        "description": description,
        "frames": int(rows.size),
        "valid": base64.b64encode(valid.astype(np.uint8).tobytes()).decode(),
        "backbone_samples": int(backbone.shape[1]),
        "tendon_stations": int(tendons.shape[2]),
        "rotors": {
            "count": n_rotors,
            "positions": rotor_positions(params.rotors).tolist(),
            "axes": rotor_axes(params.rotors).tolist(),
            "max_thrust": params.rotors.max_thrust,
            "radius": params.rotors.radius,
        },
        "arm": {
            "length": params.arm.length,
            "disk_count": params.arm.disk_count,
            "disk_radius": params.arm.disk_radius,
            "max_tension": params.tendons.max_tension,
        },
        "surfaces": surface_data(params),
        "plane_patch": PLANE_PATCH_M,
        "payload_density": PAYLOAD_DENSITY,
        "float64": {
            "t": _b64(tab["t"][rows], np.float64),
            "pose": _b64(vehicle(pick(*COORDINATE_NAMES[:6])), np.float64),
        },
        "float32": {
            "backbone": _b64(backbone, np.float32),
            "tendons": _b64(tendons, np.float32),
            "tip": _b64(pick("tip_x", "tip_y", "tip_z"), np.float32),
            "reference": _b64(pick("x_ref", "y_ref", "z_ref"), np.float32),
            "thrust": _b64(vehicle(pick(*thrusts)), np.float32),
            "tension": _b64(vehicle(pick("tension_1", "tension_2", "tension_3")), np.float32),
            "position_error": _b64(e_pos, np.float32),
            "theta": _b64(theta, np.float32),
            **extra,
        },
    }


def _asset(name: str) -> str:
    return resources.files(__package__).joinpath(name).read_text(encoding="utf-8")


#: characters of JSON that HTML would read inside a script element (``</script>``, ``<!--``
#: entering its escaped states), written as JSON escapes instead
_JSON_IN_HTML = {ord("<"): "\\u003c", ord(">"): "\\u003e", ord("&"): "\\u0026"}
_PLACEHOLDER = re.compile(r"\{\{(TITLE|CSP|THREE_JS|REPLAY_DATA)\}\}")
_MODULE_SCRIPT = re.compile(r'<script type="module">(.*?)</script>', re.S)
_STYLE = re.compile(r"<style>(.*?)</style>", re.S)


def data_block(data: dict) -> str:
    """JSON for a ``<script type="application/json">`` element: nothing in it can end the
    element or open a comment (strings from folder names and scenarios included)."""
    return json.dumps(data, separators=(",", ":"), allow_nan=False).translate(_JSON_IN_HTML)


def content_security_policy(page: str) -> str:
    """The page's policy: its one module script and its style element by their sha256 (an
    injected script or inline handler does not run), three.js from the blob: URL that
    script makes, nothing from anywhere else (no network, no forms, no base URL)."""
    digest = lambda text: "'sha256-" + base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode() + "'"
    (script,), (style,) = _MODULE_SCRIPT.findall(page), _STYLE.findall(page)
    return (
        f"default-src 'none'; script-src {digest(script)} blob:; style-src {digest(style)}; "
        "base-uri 'none'; form-action 'none'"
    )


def replay_html(
    tab: dict[str, np.ndarray],
    params: ACMSParams,
    title: str = "",
    rate_hz: float | None = DISPLAY_RATE_HZ,
    description: str = "",
    grasps=(),
) -> str:
    """The page: template, three.js and the data (:func:`replay_data`), inlined (in one pass:
    text put in is not searched for placeholders again)."""
    three = _asset("three.module.min.js")
    if "</script" in three.lower() or "<!--" in three:  # would end or confuse the inline script element
        raise ValueError("three.module.min.js cannot be inlined in a script element")
    page = _asset("replay.html")
    values = {
        "TITLE": html.escape(title or "ACMS replay"),
        "CSP": content_security_policy(page),
        "THREE_JS": three,
        "REPLAY_DATA": data_block(replay_data(tab, params, title, rate_hz, description, grasps)),
    }
    return _PLACEHOLDER.sub(lambda m: values[m.group(1)], page)


def run_scenario(run_dir: Path):
    """The scenario the run flew: its scenario.toml (the scenario as run, after --set and
    --params), else the scenario named in its metrics.json, else None."""
    from ..sim.scenario import load_scenario

    resolved = Path(run_dir) / "scenario.toml"
    if resolved.is_file():
        return load_scenario(str(resolved))
    metrics = Path(run_dir) / "metrics.json"
    name = json.loads(metrics.read_text()).get("scenario") if metrics.is_file() else None
    try:
        return load_scenario(name) if name else None
    except (FileNotFoundError, ValueError):
        return None


def write_replay(
    run_dir: Path,
    params: ACMSParams | None = None,
    out: Path | None = None,
    title: str | None = None,
    open_browser: bool = False,
) -> Path:
    """Write ``replay.html`` (or out) for the run in run_dir; returns its path."""
    run_dir = Path(run_dir)
    csv = run_dir / "timeseries.csv"
    t = read_csv_column(csv, "t")  # the frames are chosen first: a long run's file is not read whole
    timed = np.flatnonzero(np.isfinite(t))
    if not timed.size:
        raise ValueError("the run has no row with a finite time t")
    tab = read_csv(csv, timed[frame_rows(t[timed], DISPLAY_RATE_HZ)])
    scenario = run_scenario(run_dir)
    if params is None:
        params = scenario.plant if scenario is not None else ACMSParams()
    out = Path(out) if out is not None else run_dir / REPLAY_NAME
    grasps = [(k * scenario.step, m) for k, m in scenario.events] if scenario is not None else []
    page = replay_html(
        tab,
        params,
        title if title is not None else run_dir.name,
        rate_hz=None,  # tab: the frames
        description=scenario.description if scenario is not None else "",
        grasps=grasps,
    )
    write_text(out, page)  # atomically: a reader never sees half a page
    if open_browser:
        webbrowser.open(out.resolve().as_uri())
    return out

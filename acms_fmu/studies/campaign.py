"""Campaigns: many closed-loop runs of one scenario, its settings varied over grids and
random samples, run as Dask tasks on the cores of this machine (an embedded LocalCluster)
or on any Dask cluster by address, into one table with a row per run.

A spec (TOML) names a base scenario and the factors::

    name = "robustness"         # names the campaign (default: the spec's file name)
    scenario = "helix"          # a packaged scenario or a scenario file (relative to the spec)
    mode = "in-process"         # or "fmu": every run through the three FMUs (fmus = DIR)
    seed = 2026                 # random samples: numpy's default_rng(seed)
    samples = 500               # how many random samples (needed with random factors)
    keep = "worst:5"            # time series of the 5 worst runs; "all" or "none"
    rank = "position_rms_norm_m"  # what "worst" ranks by (a table column)
    [set]                       # fixed settings, as acms simulate --set
    duration = 30.0
    [factors]                   # one distribution per dotted scenario key
    "controller.adaptation" = { values = [true, false] }
    "uncertainty.uav_mass_scale" = { uniform = [0.5, 1.5] }

Grid factors (``values``, ``linspace = [start, stop, count]``) are crossed with each
other; the random ones (``uniform = [lo, hi]``, ``normal = [mean, std]``,
``loguniform = [lo, hi]``, ``choice = [a, b, ...]``) are drawn ``samples`` times together,
and every sample is crossed with every grid point (so the grid levels see the same samples).

A run is identified by a hash of its resolved scenario (every setting as run) and its mode:
the table ``runs.csv`` / ``runs.parquet`` in the output directory gains rows as tasks
finish, and running the same spec into the same directory again runs only the missing
ones. A run that diverges or fails is a row with its status and reason.

A scenario with a controller class of one's own (``controller.class = "package.module:Class"``
and its ``[controller.options]``, factors among them) runs in process as ``acms simulate``
runs it, and with ``mode = "fmu"`` through the FMU of that class: the campaign builds one
controller FMU per distinct class and options (``acms build-controller-fmu``, into
``controller-fmus/`` of the output directory, again at every call that has runs to do: the
class's source may have changed), and the cosim master drives it with the plant and
reference FMUs of ``fmus``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..model import toml_format
from ..model.params import ParameterError
from ..names import COORDINATE_NAMES
from ..validation import is_finite_number

GRID = ("values", "linspace")
RANDOM = ("uniform", "normal", "loguniform", "choice")
DISTRIBUTIONS = GRID + RANDOM
MODES = ("in-process", "fmu")
_SPEC_KEYS = {
    "name",
    "scenario",
    "mode",
    "fmus",
    "seed",
    "samples",
    "keep",
    "rank",
    "batch",
    "set",
    "factors",
    "description",
    "max_runs",
}
#: the most runs a spec may design unless it raises ``max_runs``: each run is a row and a
#: resolved scenario held in memory while the campaign runs (about 10 kB), so 10^5 runs
#: are about 1 GB before the first one starts
DEFAULT_MAX_RUNS = 100_000
#: a campaign's name names its output folder (out/campaign-NAME): one path component
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
#: what a run's row may say of it (run_batch, the runs' metrics)
STATUSES = ("completed", "diverged", "failed")
#: the largest cell runs.csv is read with (a reason with a traceback stays far below it)
CSV_CELL_LIMIT = 1 << 20

#: the first columns of the table; then the factors, then ``METRIC_COLUMNS``, then the final state
RUN_COLUMNS = ["run_id", "index", "status", "reason", "time_reached_s"]
_AXES = {"position": ("x", "y", "z"), "attitude": ("roll", "pitch", "yaw"), "arm": ("q1", "q2")}
_METRIC_KEYS = [
    "position_rms_m",
    "position_max_m",
    "attitude_rms_rad",
    "attitude_max_rad",
    "arm_rms_rad",
    "arm_max_rad",
    "thrust_range_window_n",
    "tension_range_window_n",
    "thrust_saturation_time_s",
    "tension_clip_time_s",
    "wall_time_s",
    "realtime_factor",
    # a force task's (report.force_metrics; None for other runs)
    "force_rms_error_n",
    "force_max_error_n",
    "contact_lost_s",
]
#: the metrics that are one number (the others are per axis or a range)
_SCALAR_METRICS = (
    "thrust_saturation_time_s",
    "tension_clip_time_s",
    "wall_time_s",
    "realtime_factor",
    "force_rms_error_n",
    "force_max_error_n",
    "contact_lost_s",
)
_NORMS = {
    "position_rms_norm_m": "position_rms_m",
    "position_max_norm_m": "position_max_m",
    "attitude_rms_norm_rad": "attitude_rms_rad",
    "arm_rms_norm_rad": "arm_rms_rad",
}
STATE_NAMES = COORDINATE_NAMES  # report.STATE (importing report loads numba; acms --help builds this parser)
FINAL_COLUMNS = [f"final_{n}" for n in STATE_NAMES] + [f"final_{n}_dot" for n in STATE_NAMES]
#: timings: they differ between runs of the same scenario (not part of a run's result)
TIMING_COLUMNS = ("wall_time_s", "realtime_factor", "worker")
#: where a campaign in FMU mode builds the controller FMUs of its runs' controller classes
CONTROLLER_FMU_DIR = "controller-fmus"
#: FMU masters a worker keeps open (one per controller FMU): a campaign over many controller
#: options does not hold every FMU instantiated
MAX_MASTERS = 4


def _metric_names(key: str, n: int) -> list[str]:
    """Columns of a metric list: position_rms_m -> position_rms_x_m, ..."""
    stem, _, unit = key.rpartition("_")
    kind = key.split("_")[0]
    if "range" in key:
        suffixes = ("min", "max")
    else:
        suffixes = _AXES.get(kind, tuple(str(i + 1) for i in range(n)))
    return [f"{stem}_{s}_{unit}" for s in suffixes[:n]]


def metric_columns() -> list[str]:
    cols: list[str] = list(_NORMS)
    sizes = {"position": 3, "attitude": 3, "arm": 2}
    for key in _METRIC_KEYS:
        kind = key.split("_")[0]
        if key in _SCALAR_METRICS:
            cols.append(key)
        else:
            cols += _metric_names(key, 2 if "range" in key else sizes[kind])
    return cols


METRIC_COLUMNS = metric_columns()


def flatten_metrics(metrics: dict) -> dict[str, Any]:
    """The table's metric columns of one run's metrics (metrics.json); missing ones None."""
    row: dict[str, Any] = {c: None for c in METRIC_COLUMNS}
    for key in _METRIC_KEYS:
        v = metrics.get(key)
        if v is None:
            continue
        if isinstance(v, list):
            row.update(zip(_metric_names(key, len(v)), (float(x) for x in v)))
        else:
            row[key] = float(v)
    for norm, key in _NORMS.items():
        if metrics.get(key) is not None:
            row[norm] = float(math.sqrt(sum(float(x) ** 2 for x in metrics[key])))
    return row


# --- the spec --------------------------------------------------------------------------


@dataclass(frozen=True)
class Factor:
    key: str  # dotted scenario key
    distribution: str  # one of DISTRIBUTIONS
    args: tuple

    @property
    def grid(self) -> bool:
        return self.distribution in GRID

    def levels(self) -> list:
        """The grid's values."""
        if self.distribution == "values":
            return list(self.args)
        start, stop, count = self.args
        return [float(x) for x in np.linspace(start, stop, int(count))]

    def draw(self, rng: np.random.Generator, n: int) -> list:
        """n random values."""
        d, a = self.distribution, self.args
        if d == "uniform":
            return [float(x) for x in rng.uniform(a[0], a[1], n)]
        if d == "normal":
            return [float(x) for x in rng.normal(a[0], a[1], n)]
        if d == "loguniform":
            return [float(x) for x in np.exp(rng.uniform(math.log(a[0]), math.log(a[1]), n))]
        return [a[i] for i in rng.integers(0, len(a), n)]  # choice


@dataclass(frozen=True)
class CampaignSpec:
    path: Path
    scenario: str  # packaged name or a resolved file path
    mode: str = "in-process"
    fmus: Path = Path("fmus")
    seed: int = 0
    samples: int = 0
    keep: str = "none"
    rank: str = "position_rms_norm_m"
    batch: int = 0  # runs per task; 0: chosen from the run count and the workers
    sets: tuple[tuple[str, Any], ...] = ()
    factors: tuple[Factor, ...] = ()
    description: str = ""
    title: str = ""  # the spec's name; default: its file name
    max_runs: int = DEFAULT_MAX_RUNS  # the most runs the design may have

    @property
    def name(self) -> str:
        return self.title or self.path.stem

    def keep_count(self) -> int | None:
        """How many runs keep their time series: None for all."""
        if self.keep == "all":
            return None
        if self.keep == "none":
            return 0
        return int(self.keep.split(":")[1])


def _bad(key: str, why: str) -> ParameterError:
    return ParameterError(f"campaign spec: {key}: {why}")


def _flatten(table: dict, prefix: str, is_leaf, where: str) -> dict[str, Any]:
    """Nested TOML tables to dotted keys (``[factors.uncertainty.uav_mass_scale]`` and
    ``"uncertainty.uav_mass_scale" = {...}`` alike); is_leaf(value) stops the descent, and
    an empty table is a leaf (the caller refuses it by name). One key spelled both ways is
    refused: TOML keeps both, and one of them would silently win."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        inner = _flatten(v, f"{key}.", is_leaf, where) if isinstance(v, dict) and v and not is_leaf(v) else {key: v}
        for name, value in inner.items():
            if name in out:
                raise _bad(f"{where}.{name}", "is given twice (dotted and as a nested table): keep one spelling")
            out[name] = value
    return out


def _factor(key: str, value) -> Factor:
    name = f"factors.{key}"
    if not isinstance(value, dict) or not value:
        raise _bad(name, f"must be a table with one distribution, one of {', '.join(DISTRIBUTIONS)}")
    if len(value) != 1:
        raise _bad(name, f"has {', '.join(value)}: give exactly one distribution")
    dist, args = next(iter(value.items()))
    if dist not in DISTRIBUTIONS:
        raise _bad(name, f"unknown distribution {dist!r}; known: {', '.join(DISTRIBUTIONS)}")
    where = f"{name}.{dist}"
    if not isinstance(args, list) or not args:
        raise _bad(where, "must be a non-empty list")
    if dist in ("values", "choice"):
        return Factor(key, dist, tuple(args))
    if dist == "linspace":
        if (
            len(args) != 3
            or not all(is_finite_number(x) for x in args[:2])
            or not isinstance(args[2], int)
            or isinstance(args[2], bool)
            or args[2] < 1
        ):
            raise _bad(where, "must be [start, stop, count] with finite numbers and an integer count >= 1")
        return Factor(key, dist, tuple(args))
    if len(args) != 2 or not all(is_finite_number(x) for x in args):
        raise _bad(where, "must be two finite numbers")
    lo, hi = float(args[0]), float(args[1])
    if dist == "normal" and hi < 0:
        raise _bad(where, f"standard deviation {hi!r} must be >= 0")
    if dist in ("uniform", "loguniform") and not lo < hi:
        raise _bad(where, f"needs low < high, got [{lo!r}, {hi!r}]")
    if dist == "loguniform" and lo <= 0:
        raise _bad(where, f"needs low > 0, got {lo!r}")
    return Factor(key, dist, (lo, hi))


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and check a spec; every run's scenario is checked by :func:`expand`."""
    from ..sim.scenario import read_toml  # numba: not at parser build

    path = Path(path)
    data = read_toml(path, "campaign spec")
    unknown = set(data) - _SPEC_KEYS
    if unknown:
        raise _bad(", ".join(sorted(unknown)), f"unknown key(s); known: {', '.join(sorted(_SPEC_KEYS))}")
    if "scenario" not in data or not isinstance(data["scenario"], str):
        raise _bad("scenario", "required: a packaged scenario name (helix, infinity) or a scenario file")
    from ..sim.scenario import SCENARIOS

    scenario = data["scenario"]
    if scenario not in SCENARIOS:
        file = Path(scenario).expanduser()
        scenario = str(file if file.is_absolute() else path.parent / file)
        if not Path(scenario).is_file():
            raise _bad("scenario", f"no scenario {data['scenario']!r}: give one of {', '.join(SCENARIOS)} or a file")
    mode = data.get("mode", "in-process")
    if mode not in MODES:
        raise _bad("mode", f"{mode!r} is invalid: must be one of {', '.join(MODES)}")
    for key in ("seed", "samples", "batch"):
        v = data.get(key, 0)
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise _bad(key, f"{v!r} is invalid: must be an integer >= 0")
    keep = data.get("keep", "none")
    ok = isinstance(keep, str) and (
        keep in ("all", "none") or (keep.startswith("worst:") and keep[6:].isdigit() and int(keep[6:]) >= 1)
    )
    if not ok:
        raise _bad("keep", f'{keep!r} is invalid: must be "none", "all" or "worst:N" (N >= 1)')
    rank = data.get("rank", "position_rms_norm_m")
    if rank not in METRIC_COLUMNS:
        raise _bad("rank", f"{rank!r} is not a metric column; known: {', '.join(METRIC_COLUMNS)}")
    sets = data.get("set", {})
    if not isinstance(sets, dict):
        raise _bad("set", "must be a table of scenario settings ([set] with key = value lines)")
    sets = _flatten(sets, "", lambda v: False, "set")
    factors = data.get("factors", {})
    if not isinstance(factors, dict):
        raise _bad("factors", 'must be a table ([factors] with "key" = { distribution = [...] } lines)')
    factors = _flatten(
        factors,
        "",
        lambda v: any(k in DISTRIBUTIONS for k in v) or not all(isinstance(x, dict) for x in v.values()),
        "factors",
    )
    spec_factors = tuple(_factor(k, v) for k, v in factors.items())
    clash = set(sets) & set(factors)
    if clash:
        raise _bad(", ".join(sorted(clash)), "is both in [set] and a factor")
    random = [f for f in spec_factors if not f.grid]
    samples = data.get("samples", 0)
    if random and samples < 1:
        raise _bad("samples", f"random factors ({', '.join(f.key for f in random)}) need samples >= 1")
    if samples and not random:
        raise _bad("samples", "is set but no factor is random (uniform, normal, loguniform, choice)")
    title = data.get("name", "")
    if not isinstance(title, str) or (title and not _SAFE_NAME.fullmatch(title)):
        raise _bad(
            "name",
            f"{title!r} is invalid: must be a name of letters, digits, '.', '_' and '-' (it names "
            "the output folder out/campaign-NAME)",
        )
    max_runs = data.get("max_runs", DEFAULT_MAX_RUNS)
    if not isinstance(max_runs, int) or isinstance(max_runs, bool) or max_runs < 1:
        raise _bad("max_runs", f"{max_runs!r} is invalid: must be an integer >= 1")
    fmus = Path(data.get("fmus", "fmus")).expanduser()
    return CampaignSpec(
        path=path,
        scenario=scenario,
        mode=mode,
        fmus=fmus if fmus.is_absolute() else path.parent / fmus,
        seed=data.get("seed", 0),
        samples=samples,
        keep=keep,
        rank=rank,
        batch=data.get("batch", 0),
        sets=tuple(sets.items()),
        factors=spec_factors,
        description=str(data.get("description", "")),
        title=title,
        max_runs=max_runs,
    )


# --- the runs --------------------------------------------------------------------------


@dataclass
class Run:
    index: int
    values: dict[str, Any]  # factor key -> value
    resolved: dict  # every setting as run (Scenario.resolved)
    run_id: str
    scenario: Any = field(repr=False, default=None)


def assignments(spec: CampaignSpec, values: dict[str, Any]) -> list[str]:
    """The ``--set`` arguments of one run (acms simulate SCENARIO --set ... runs the same)."""
    return [f"{k}={toml_format.toml_value(v)}" for k, v in (*spec.sets, *values.items())]


def run_identity(resolved: dict, mode: str) -> str:
    """The hash naming a run: its resolved scenario (the name aside) and its mode."""
    body = {k: v for k, v in resolved.items() if k != "name"}
    text = json.dumps({"mode": mode, "scenario": body}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def design_size(spec: CampaignSpec) -> int:
    """How many runs the design has (before identical runs are merged)."""
    n = max(1, spec.samples) if any(not f.grid for f in spec.factors) else 1
    for f in spec.factors:
        if f.grid:
            n *= len(f.args) if f.distribution == "values" else int(f.args[2])
    return n


def design(spec: CampaignSpec):
    """Factor values of every run, one at a time: the grid crossed with the random samples.
    A design larger than the spec's ``max_runs`` is refused before anything is generated."""
    import itertools

    n = design_size(spec)
    if n > spec.max_runs:
        raise _bad(
            "max_runs",
            f"the design has {n} runs, more than max_runs = {spec.max_runs}: give "
            f"max_runs = {n} in the spec to run them all (each run holds about 10 kB while the "
            "campaign runs)",
        )
    grid = [f for f in spec.factors if f.grid]
    random = [f for f in spec.factors if not f.grid]
    keys = [f.key for f in grid]
    if not random:
        yield from (dict(zip(keys, combo)) for combo in itertools.product(*(f.levels() for f in grid)))
        return
    rng = np.random.default_rng(spec.seed)
    draws = {f.key: f.draw(rng, spec.samples) for f in random}
    for i in range(spec.samples):
        sample = {k: draws[k][i] for k in draws}
        yield from ({**dict(zip(keys, combo)), **sample} for combo in itertools.product(*(f.levels() for f in grid)))


def expand(spec: CampaignSpec) -> list[Run]:
    """Every run with its scenario, checked: a setting a scenario refuses is a ParameterError
    naming the factor or setting (before anything runs). Identical runs are kept once."""
    from ..sim.scenario import load_scenario  # numba: not at parser build

    runs: list[Run] = []
    seen: set[str] = set()
    for values in design(spec):
        try:
            scenario = load_scenario(spec.scenario, assignments(spec, values))
        except ParameterError as exc:
            what = ", ".join(f"{k} = {toml_format.toml_value(v)}" for k, v in values.items()) or "the base settings"
            raise ParameterError(f"campaign spec {spec.path}: with {what}: {exc}") from None
        if spec.mode == "fmu":
            from ..cosim.system import scenario_parameters

            try:  # (a class of one's own takes the gains it declares: not checked as ACMSController's)
                scenario_parameters(scenario, builtin_controller=not scenario.controller_class)
            except ValueError as exc:
                raise ParameterError(f'campaign spec {spec.path}: mode = "fmu": {exc}') from None
        resolved = scenario.resolved()
        rid = run_identity(resolved, spec.mode)
        if rid in seen:
            continue
        seen.add(rid)
        runs.append(Run(len(runs), values, resolved, rid, scenario))
    return runs


# --- what a worker does ----------------------------------------------------------------

#: per worker process: one FMU master per FMU directory and controller FMU (None: the
#: built-in ACMSController), reset per run; at most MAX_MASTERS, the oldest closed first
_MASTERS: dict[tuple[str, str | None], Any] = {}


def _fmu_master(key: tuple[str, str | None], system):
    """A Master for these FMUs, extracted once per worker process and reset per run."""
    from ..cosim.master import Master

    m = _MASTERS.get(key)
    if m is None:
        while len(_MASTERS) >= MAX_MASTERS:
            _MASTERS.pop(next(iter(_MASTERS))).close()
        m = _MASTERS[key] = Master(system, 0.01)
    return m


def run_one(
    resolved: dict, mode: str = "in-process", fmu_dir: str = "fmus", controller_fmu: str | None = None
) -> tuple[dict, Any]:
    """One run of a resolved scenario: (metrics as acms simulate writes them, the
    recorder: its rows are the time series). In FMU mode a scenario's controller class runs
    as ``controller_fmu`` (:func:`build_controller_fmus`)."""
    from ..sim.scenario import build_scenario

    scenario = build_scenario(resolved)
    if mode == "fmu":
        from ..cosim.run import run_cosim
        from ..cosim.system import scenario_system

        key = (str(fmu_dir), controller_fmu)
        system = scenario_system(
            scenario, Path(fmu_dir), None if controller_fmu is None else Path(controller_fmu), check=key not in _MASTERS
        )
        rec, metrics = run_cosim(
            system,
            scenario.step,
            scenario.transient,
            progress=False,
            master=_fmu_master(key, system),
            scenario=scenario,
        )
    else:
        from ..sim.simulate import run_closed_loop

        rec, metrics = run_closed_loop(scenario, progress=False)
    return metrics, rec


def result_row(run_id: str, metrics: dict, rec) -> dict[str, Any]:
    """A table row (without the factors) of one run's metrics and its recorder."""
    row: dict[str, Any] = {
        "run_id": run_id,
        "status": metrics.get("status"),
        "reason": metrics.get("reason", ""),
        "time_reached_s": metrics.get("time_reached_s"),
    }
    row.update(flatten_metrics(metrics))
    o = rec.layout if rec is not None else None
    final = rec.last[o.xi : o.xi_dot + 8] if rec is not None and rec.k else [None] * 16
    row.update(zip(FINAL_COLUMNS, (None if v is None else float(v) for v in final)))
    return row


def run_batch(
    batch: list[tuple[str, dict, bool]], mode: str, fmu_dir: str, controller_fmus: dict[str, str] | None = None
) -> list[tuple[dict, Any]]:
    """A Dask task: several runs (run_id, resolved scenario, keep its time series); returns
    per run (row, raw time-series rows or None). A run that raises is a row with status
    "failed" and the error; the other runs of the batch go on. ``controller_fmus``: {run_id:
    controller FMU} of the runs with a controller class in FMU mode."""
    import socket

    worker = f"{socket.gethostname()}:{os.getpid()}"
    out = []
    for run_id, resolved, keep in batch:
        try:
            metrics, rec = run_one(resolved, mode, fmu_dir, (controller_fmus or {}).get(run_id))
            row = result_row(run_id, metrics, rec)
            series = rec.raw.copy() if keep and rec.k else None
        except Exception as exc:  # a failed run is a row, never the end of the campaign
            row = result_row(run_id, {"status": "failed", "reason": f"{type(exc).__name__}: {exc}"}, None)
            series = None
        row["worker"] = worker
        out.append((row, series))
    return out


def controller_identity(scenario) -> str:
    """The hash naming a scenario's controller FMU: its class and options."""
    text = json.dumps({"class": scenario.controller_class, "options": scenario.controller_options}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def build_controller_fmus(runs: list[Run], out_dir: Path, log=print) -> dict[str, str]:
    """{run_id: controller FMU} of the runs whose scenario has a controller class: one FMU per
    distinct class and options (``acms build-controller-fmu``: the options are written into
    the FMU), in out_dir/CONTROLLER_FMU_DIR, named by the class and :func:`controller_identity`."""
    from ..packaging.plugin_build import build_controller_fmu

    built: dict[str, str] = {}
    paths: dict[str, str] = {}
    for run in runs:
        s = run.scenario
        if not s.controller_class:
            continue
        key = controller_identity(s)
        if key not in built:
            path = (
                Path(out_dir)
                / CONTROLLER_FMU_DIR
                / f"{s.controller_class.rpartition('.')[2].replace(':', '.')}-{key}.fmu"
            )
            build_controller_fmu(
                s.controller_class,
                path,
                option="controller.class",
                options=s.controller_options,
                time_limit=s.controller_time_limit,
            )
            built[key] = str(path)
        paths[run.run_id] = built[key]
    if built:
        log(f"built {len(built)} controller FMU(s) in {Path(out_dir) / CONTROLLER_FMU_DIR}")
    return paths


def warm_up_worker() -> str:
    """Load (on a cold cache: compile) the compiled loop in this process; returns the pid."""
    from ..sim.scenario import load_scenario  # numba: not at parser build
    from ..sim.simulate import run_closed_loop

    run_closed_loop(load_scenario("helix", ["duration=0.02"]), progress=False)
    return str(os.getpid())


# --- the table -------------------------------------------------------------------------


class ResultTable:
    """runs.csv (appended as runs finish, the record resume reads) and runs.parquet
    (rewritten from it, at most every ``parquet_every`` s and at the end)."""

    def __init__(
        self,
        out_dir: Path,
        factor_keys: list[str],
        run_ids=None,
        parquet_every: float = 2.0,
        log=print,
        force: bool = False,
    ):
        """run_ids: the spec's runs. A runs.csv holding rows of other runs (another spec's, or
        an earlier version of this one) is refused with a ParameterError naming the folder and
        ``--force``; ``force`` drops those rows instead (with a warning)."""
        self.out_dir = Path(out_dir)
        self.csv_path, self.parquet_path = self.out_dir / "runs.csv", self.out_dir / "runs.parquet"
        self.columns = RUN_COLUMNS + list(factor_keys) + METRIC_COLUMNS + FINAL_COLUMNS + ["worker"]
        self.rows: dict[str, dict] = {}
        self._every, self._written = parquet_every, 0.0
        self._read(None if run_ids is None else set(run_ids), log, force)

    def _read(self, run_ids: set[str] | None, log, force: bool = False) -> None:
        if not self.csv_path.is_file():
            return
        cut, foreign, repeated, others = False, 0, 0, 0
        csv.field_size_limit(CSV_CELL_LIMIT)
        try:
            with open(self.csv_path, newline="") as fh:
                reader = csv.DictReader(fh)
                header = reader.fieldnames or []
                for rec in reader:
                    foreign += cut  # a malformed line before this one was not cut by an interruption
                    cut = None in rec or any(v is None for v in rec.values())
                    if cut:  # a line cut by an interruption (if it is the last), or not ours
                        continue
                    run_id = rec.get("run_id") or ""
                    if (run_ids is not None and run_id not in run_ids) or rec.get("status") not in STATUSES:
                        foreign += 1  # another spec's run, or not a row of ours at all
                        others += rec.get("status") in STATUSES
                        continue
                    repeated += run_id in self.rows
                    # the run id stays text: a hash such as "1e50..." is not a number
                    self.rows[run_id] = {k: v if k == "run_id" else _parse(v) for k, v in rec.items()}
        except (csv.Error, UnicodeDecodeError) as exc:
            log(f"warning: {self.csv_path} cannot be read ({exc}); its runs will run again")
            self.rows.clear()
            header = []
        if others and not force:  # never mixed, never lost: nothing is written
            raise ParameterError(
                f"{self.out_dir} holds the results of {others} run(s) that are not runs of this campaign spec "
                f"(another spec's, or of an earlier version of this one: {self.csv_path}); give another --out, "
                "or --force to drop those rows and run this spec there"
            )
        if foreign or repeated:
            log(
                f"warning: {self.csv_path}: {foreign} row(s) of other runs or not rows of this table dropped, "
                f"{repeated} repeated row(s) kept once"
            )
        # another spec or version wrote it, an interruption cut its last line, or rows were
        # dropped: rewrite it with the rows kept and these columns, so that appending starts
        # a new line and the CSV and the Parquet file hold the same rows
        if header != self.columns or cut or foreign or repeated:
            self._rewrite()

    def _rewrite(self) -> None:
        tmp = self.csv_path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, self.columns, extrasaction="ignore")
            w.writeheader()
            for row in self.rows.values():
                w.writerow({k: toml_format.cell_text(row.get(k)) for k in self.columns})
        os.replace(tmp, self.csv_path)

    def done(self) -> set[str]:
        return set(self.rows)

    def add(self, rows: list[dict]) -> None:
        new = not self.csv_path.is_file()
        with open(self.csv_path, "a", newline="") as fh:
            w = csv.DictWriter(fh, self.columns, extrasaction="ignore")
            if new:
                w.writeheader()
            for row in rows:
                w.writerow({k: toml_format.cell_text(row.get(k)) for k in self.columns})
                self.rows[row["run_id"]] = row
            fh.flush()
        if time.monotonic() - self._written >= self._every:
            self.write_parquet()

    def write_parquet(self) -> Path:
        import pyarrow as pa
        import pyarrow.parquet as pq

        cols = {c: [r.get(c) for r in self.rows.values()] for c in self.columns}
        arrays = {}
        for c, v in cols.items():
            try:
                arrays[c] = pa.array(v)
            except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed types (a choice of strings and numbers)
                arrays[c] = pa.array([None if x is None else str(x) for x in v])
        tmp = self.parquet_path.with_suffix(".parquet.tmp")
        pq.write_table(pa.table(arrays), tmp)
        os.replace(tmp, self.parquet_path)
        self._written = time.monotonic()
        return self.parquet_path


def _parse(text: str):
    """A CSV cell back to its value (floats exactly: they were written with repr)."""
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        pass
    if text.startswith("["):
        import tomllib

        try:
            return tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            pass
    return text


# --- the driver ------------------------------------------------------------------------


class CampaignProgress:
    """One line on stderr: runs done / failed, rate and ETA."""

    def __init__(self, total: int, enabled: bool | None = None):
        self.total, self.done, self.failed = total, 0, 0
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._start, self._last = time.perf_counter(), 0.0

    def update(self, done: int, failed: int) -> None:
        self.done += done
        self.failed += failed
        now = time.perf_counter()
        if not self.enabled or (now - self._last < 0.2 and self.done < self.total):
            return
        self._last = now
        elapsed = now - self._start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac)
        sys.stderr.write(
            f"\rcampaign [{bar:<30}] {self.done}/{self.total} runs, {self.failed} failed, "
            f"{rate:.1f} runs/s, ETA {eta:.0f} s "
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def start_client(workers: int | None = None, scheduler: str | None = None, dashboard: bool = True):
    """A Dask client: to the scheduler at an address, or to an embedded LocalCluster of
    ``workers`` single-threaded processes (default: the cores), bound to 127.0.0.1, with
    the dashboard on a free port when bokeh (which serves it) is installed."""
    import importlib.util

    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    dashboard = dashboard and importlib.util.find_spec("bokeh") is not None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0" if dashboard else None,
    )
    return Client(cluster), cluster


def dashboard_link(client, cluster) -> str | None:
    """The Dask dashboard's address when it serves pages, else None: an embedded cluster's
    (``cluster``) only with bokeh installed (without it the scheduler's HTTP port answers
    404, though its services list a dashboard); a cluster by address (``cluster`` None):
    what its scheduler announces."""
    import importlib.util

    if cluster is not None and importlib.util.find_spec("bokeh") is None:
        return None
    return client.dashboard_link if client.scheduler_info().get("services", {}).get("dashboard") else None


def _batches(todo: list[Run], keep_all: bool, size: int) -> list[list[tuple[str, dict, bool]]]:
    items = [(r.run_id, r.resolved, keep_all) for r in todo]
    return [items[i : i + size] for i in range(0, len(items), size)]


def batch_size(n_runs: int, n_workers: int, requested: int = 0) -> int:
    """Runs per task: about 16 tasks per worker (even load, live progress), at most 64
    runs (a task's result stays small), at least one."""
    if requested:
        return requested
    return max(1, min(64, math.ceil(n_runs / (16 * max(1, n_workers)))))


def run_campaign(
    spec: CampaignSpec,
    out_dir: Path,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool | None = None,
    dashboard: bool = True,
    log=print,
    figures: bool = True,
    force: bool = False,
) -> dict:
    """Run what is missing of the spec into out_dir; returns a summary (counts, paths).
    ``figures``: the summary's PNGs too (summary.md always). An out_dir holding other runs'
    results is refused (:class:`ResultTable`) unless ``force``."""
    from .campaign_report import write_report

    out_dir = Path(out_dir)
    runs = expand(spec)  # every scenario checked before anything runs
    if spec.mode == "fmu" and runs and not runs[0].scenario.controller_class:
        _check_fmus(spec, runs[0])  # (a controller class's run: once its FMU is built)
    out_dir.mkdir(parents=True, exist_ok=True)
    factor_keys = [f.key for f in spec.factors]
    table = ResultTable(out_dir, factor_keys, [r.run_id for r in runs], log=log, force=force)
    done = table.done()
    todo = [r for r in runs if r.run_id not in done]
    by_id = {r.run_id: r for r in runs}
    keep_n = spec.keep_count()
    log(
        f"campaign {spec.name}: {len(runs)} runs, {len(runs) - len(todo)} already in {table.csv_path}, "
        f"{len(todo)} to run ({spec.mode})"
    )
    elapsed = 0.0
    # a finished campaign starts no cluster (it took 30 s to say there was nothing to do)
    worst = _worst_without_series(spec, table, by_id, out_dir, keep_n) if keep_n else []
    if todo or worst:
        controllers: dict[str, str] = {}
        if spec.mode == "fmu":  # the controller FMUs of the runs to do, then the system of one of them checked
            controllers = build_controller_fmus(todo + worst, out_dir, log)
            first = (todo + worst)[0]
            _check_fmus(spec, first, controllers.get(first.run_id))
        if scheduler is None and spec.mode == "in-process":
            from ..sim.output import COMPILE_ESTIMATE_S, compiling_notice

            # compile once here, said first on a cold cache: the workers load the cache
            compiling_notice(warm_up_worker, enabled=progress is not False, about_s=COMPILE_ESTIMATE_S["compiled loop"])
        client, cluster = start_client(workers, scheduler, dashboard)
        try:
            n_workers = max(1, len(client.scheduler_info().get("workers", {})))
            link = dashboard_link(client, cluster) if dashboard else None
            if link:
                log(f"Dask dashboard: {link}")
            t0 = time.perf_counter()
            _run_tasks(
                client,
                todo,
                by_id,
                spec,
                table,
                out_dir,
                keep_n is None,
                batch_size(len(todo), n_workers, spec.batch),
                progress,
                controllers,
            )
            elapsed = time.perf_counter() - t0
            if keep_n:
                _keep_worst(client, spec, table, by_id, out_dir, keep_n, controllers)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    table.write_parquet()
    rows = [dict(table.rows[r.run_id], **r.values) for r in runs if r.run_id in table.rows]
    report = write_report(out_dir, rows, spec, figures)
    failed = sum(1 for r in rows if r.get("status") != "completed")
    return {
        "runs": len(runs),
        "ran": len(todo),
        "failed": failed,
        "elapsed_s": elapsed,
        "table": [table.csv_path, table.parquet_path],
        "report": report,
    }


def _check_fmus(spec: CampaignSpec, run: Run, controller_fmu: str | None = None) -> None:
    """The FMUs of a run exist and load, or nothing runs (not a table of failed rows)."""
    from ..cosim.system import CosimError, scenario_system

    try:
        scenario_system(run.scenario, spec.fmus, None if controller_fmu is None else Path(controller_fmu))
    except (FileNotFoundError, ValueError, CosimError) as exc:
        raise ParameterError(f'campaign spec {spec.path}: mode = "fmu": {exc}') from None


def _of_batch(controllers: dict[str, str], batch) -> dict[str, str]:
    """The controller FMUs of a batch's runs (what its task needs to know)."""
    return {item[0]: controllers[item[0]] for item in batch if item[0] in controllers}


def _run_tasks(client, todo, by_id, spec, table, out_dir, keep_all, size, progress, controllers) -> None:
    from distributed import as_completed

    bar = CampaignProgress(len(todo), progress)
    futures = [
        client.submit(run_batch, b, spec.mode, str(spec.fmus), _of_batch(controllers, b), pure=False)
        for b in _batches(todo, keep_all, size)
    ]
    try:
        for fut in as_completed(futures):
            results = fut.result()
            rows = []
            for row, series in results:
                run = by_id[row["run_id"]]
                row.update(run.values, index=run.index)
                rows.append(row)
                if series is not None:
                    _write_series(out_dir, by_id[row["run_id"]], row, series)
            table.add(rows)
            bar.update(len(rows), sum(1 for r in rows if r["status"] != "completed"))
    finally:
        bar.close()
        for f in futures:
            f.cancel()


def _write_series(out_dir: Path, run: Run, row: dict, raw: np.ndarray) -> Path:
    """runs/RUN_ID/: timeseries.csv, the row as metrics.json and the scenario as run."""
    from ..model.factory import make_model
    from ..sim.output import write_json
    from ..sim.report import Recorder

    d = out_dir / "runs" / run.run_id
    d.mkdir(parents=True, exist_ok=True)
    scenario = run.scenario
    model = make_model(scenario.plant)  # the columns acms simulate writes: contact and wind ones too
    rec = Recorder(
        model.params.rotors.count,
        len(raw),
        modes=(model.n_coordinates - 6) // 2,
        contact=model.contact if model.params.contact.surfaces else None,
        wind=scenario.wind_field(scenario.step),
    )
    rec.add_rows(raw)
    rec.write(d / "timeseries.csv")
    write_json(d / "metrics.json", {k: v for k, v in row.items()})
    (d / "scenario.toml").write_text(toml_format.dumps(run.resolved))
    return d


def _worst_without_series(spec, table, by_id, out_dir, n) -> list[Run]:
    """The runs among the n ranking worst by spec.rank whose time series is not written yet."""
    ranked = [r for r in table.rows.values() if r.get("run_id") in by_id and r.get(spec.rank) is not None]
    ranked.sort(key=lambda r: r[spec.rank], reverse=True)
    return [by_id[r["run_id"]] for r in ranked[:n] if not (out_dir / "runs" / r["run_id"] / "timeseries.csv").is_file()]


def _keep_worst(client, spec, table, by_id, out_dir, n, controllers) -> None:
    """Time series of the n runs ranking worst by spec.rank (re-run: runs are deterministic)."""
    want = _worst_without_series(spec, table, by_id, out_dir, n)
    if not want:
        return
    missing = [r for r in want if r.scenario.controller_class and r.run_id not in controllers]
    if spec.mode == "fmu" and missing:  # ranked worst only now, among the runs just done
        controllers = {**controllers, **build_controller_fmus(missing, out_dir, lambda *a: None)}
    batch = [(r.run_id, r.resolved, True) for r in want]
    fut = client.submit(run_batch, batch, spec.mode, str(spec.fmus), _of_batch(controllers, batch), pure=False)
    for row, series in fut.result():
        if series is not None:
            _write_series(out_dir, by_id[row["run_id"]], dict(table.rows[row["run_id"]]), series)


# --- the command -----------------------------------------------------------------------

EXAMPLE_ROBUSTNESS = """\
# robustness: the helix with the controller's model wrong by up to +-50 %, adaptation on and off
scenario = "helix"
seed = 2026
samples = 500                   # x 2 adaptation settings = 1000 flights
keep = "worst:5"
[set]
duration = 30.0
[factors]
"controller.adaptation" = { values = [true, false] }
"uncertainty.uav_mass_scale" = { uniform = [0.5, 1.5] }
"uncertainty.uav_inertia_scale" = { uniform = [0.5, 1.5] }
"uncertainty.arm_mass_scale" = { uniform = [0.5, 1.5] }
"""

EXAMPLE_GAINS = """\
# gain sweep: position and attitude bandwidths on a grid, 20 % heavier UAV than modelled
scenario = "helix"
keep = "none"
[set]
duration = 20.0
"uncertainty.uav_mass_scale" = 1.2
[factors]
"controller.bandwidth" = { values = [[2, 2, 2, 12, 12, 12, 6, 6], [4, 4, 4, 12, 12, 12, 6, 6],
                                     [6, 6, 6, 12, 12, 12, 6, 6]] }
"integrator.max_step" = { values = [0.01, 0.005] }
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The ``acms campaign`` subcommand."""
    p = subparsers.add_parser(
        "campaign",
        help="many runs of a scenario over grids and random samples, on Dask",
        description="Run a campaign: a base scenario with factors over scenario keys (the keys --set "
        "accepts), each run a row of runs.csv / runs.parquet in --out, with summary.md and "
        "figures. Runs in an embedded Dask LocalCluster on 127.0.0.1 (--workers) or on a Dask "
        "cluster by address (--scheduler). Running again resumes: only missing runs run.",
        epilog="spec keys: name, description, scenario, mode (in-process | fmu), fmus, seed, samples, keep (none | all | worst:N), "
        "rank, batch, max_runs (default 100000), [set], [factors] with one of: values = [...], linspace = [start, stop, count], "
        "uniform = [lo, hi], normal = [mean, std], loguniform = [lo, hi], choice = [...]\n\n"
        "example spec 1, robustness.toml:\n"
        + EXAMPLE_ROBUSTNESS
        + "\nexample spec 2, gains.toml:\n"
        + EXAMPLE_GAINS
        + "\nexamples:\n  acms campaign robustness.toml --out out/robustness\n"
        "  acms campaign gains.toml --workers 2\n"
        "  dask scheduler --host 127.0.0.1 &  dask worker tcp://127.0.0.1:8786 --nthreads 1 &\n"
        "  acms campaign robustness.toml --scheduler tcp://127.0.0.1:8786",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("spec", help="campaign spec (TOML)")
    p.add_argument("--out", help="output directory (default: out/campaign-SPEC)")
    p.add_argument("--workers", type=int, help="worker processes of the embedded cluster (default: the cores)")
    p.add_argument("--scheduler", metavar="ADDR", help="an existing Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--force",
        action="store_true",
        help="run into an --out that holds other runs' results (another spec's), dropping those rows "
        "(without it such a folder is refused; the same spec's runs are always resumed)",
    )
    p.set_defaults(func=cmd_campaign)
    return p


def cmd_campaign(args) -> int:
    if args.workers is not None and args.workers < 1:
        raise ParameterError(f"--workers {args.workers} is invalid: must be >= 1")
    spec = load_spec(args.spec)
    out = Path(args.out or f"out/campaign-{spec.name}")
    result = run_campaign(
        spec, out, args.workers, args.scheduler, progress=False if args.quiet else None, force=args.force
    )
    print(
        f"campaign {spec.name}: {result['runs']} runs ({result['ran']} run now in {result['elapsed_s']:.1f} s), "
        f"{result['failed']} not completed"
    )
    for p in [*result["table"], *result["report"]]:
        print(f"  wrote {p}")
    return 0

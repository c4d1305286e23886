"""Flights from Python: :func:`run` flies a scenario in process, :func:`load_run` reads a run's
folder; both give a :class:`Run` (the time series as a pandas DataFrame, the metrics, the
scenario as it ran, a plot).

``acms simulate`` is built on :func:`run` (it reads the scenario with the same reader,
:func:`~acms_fmu.sim.scenario.load_scenario`, from its command line's strings, and passes it
on), which flies it with :func:`~acms_fmu.sim.simulate.run_closed_loop` and writes the files
with :func:`~acms_fmu.sim.report.write_outputs`: ``run("helix", out=DIR).series`` equals
``acms simulate helix --out DIR``'s ``timeseries.csv``, and so does ``load_run(DIR).series``.
"""

from __future__ import annotations

import functools
import inspect
import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..control.interfaces import CheckedController, load_class, load_controller_class
from ..control.watchdog import Watchdog
from ..model import toml_format
from ..model.params import ACMSParams
from ..validation import ParameterError
from .output import read_csv, run_folder
from .report import write_outputs
from .scenario import Scenario, load_scenario
from .simulate import run_closed_loop


@dataclass
class Run:
    """One flight's results.

    ``metrics``: ``metrics.json`` as a dict (errors after the transient, actuator ranges, how
    the run ended); ``scenario``: the scenario as it ran, every key resolved, as TOML text;
    ``folder``: where its files are (None for a run that wrote none), ``files`` those files;
    :attr:`columns` and :attr:`series`: the time series, made on first use (a long run's
    table is not built unless asked for)."""

    metrics: dict
    scenario: str = ""
    folder: Path | None = None
    #: the files written into ``folder``, in the order written
    files: list[Path] = field(default_factory=list)
    #: makes :attr:`columns` when first asked for
    table: Callable[[], dict[str, np.ndarray]] | None = field(default=None, repr=False)

    @functools.cached_property
    def columns(self) -> dict[str, np.ndarray]:
        """The time series by column name (numpy arrays; SI units, the columns of
        ``timeseries.csv``: t, x .. uy, their rates, references, errors, thrusts, tensions, ...)."""
        return self.table() if self.table is not None else {}

    @property
    def series(self):
        """The time series as a pandas DataFrame, one row per control step, the columns in
        ``timeseries.csv``'s order."""
        import pandas as pd

        return pd.DataFrame({name: np.asarray(values) for name, values in self.columns.items()})

    @property
    def completed(self) -> bool:
        """Whether the run reached its end (``metrics["status"]``: else interrupted or diverged)."""
        return self.metrics.get("status", "completed") == "completed"

    def plot(self, *names: str, ax=None):
        """Columns against time on a matplotlib Axes (a new figure's unless ``ax``): by default
        the position errors ``e_x``, ``e_y``, ``e_z`` (m). Returns the Axes."""
        names = names or ("e_x", "e_y", "e_z")
        missing = [n for n in names if n not in self.columns]
        if missing:
            raise ParameterError(
                f"plot: no column {', '.join(map(repr, missing))}; the columns are {', '.join(self.columns)}"
            )
        if ax is None:
            import matplotlib.pyplot as plt

            ax = plt.figure().add_subplot()
        t = self.columns["t"]
        for name in names:
            ax.plot(t, self.columns[name], label=name)
        ax.set_xlabel("t (s)")
        ax.legend()
        ax.set_title(self.metrics.get("scenario", ""))
        return ax


def _toml(value: Any, key: str) -> str:
    try:
        return toml_format.toml_value(list(value) if isinstance(value, (tuple, np.ndarray)) else value, key)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{key} = {value!r} is invalid: {exc}") from None


def _flat(prefix: str, table: dict) -> dict[str, Any]:
    """{"arm": {"length": 0.6}} or {"arm.length": 0.6} as {"PREFIX.arm.length": 0.6}."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict) and value and not name.endswith(".options"):
            out.update(_flat(name, value))
        else:
            out[name] = value
    return out


def _plant_settings(plant) -> tuple[dict[str, Any], str | Path | None]:
    """(``plant.*`` settings, a parameter file) of ``run``'s ``plant`` argument."""
    if plant is None:
        return {}, None
    if isinstance(plant, (str, Path)):
        return {}, plant
    if isinstance(plant, ACMSParams):
        return _flat("plant", plant.to_dict()), None
    if isinstance(plant, dict):
        return _flat("plant", plant), None
    raise ParameterError(
        f"plant = {plant!r} is invalid: must be ACMSParams, a parameter file or a dict of "
        f"parameters by dotted name ({{'arm.length': 0.6}})"
    )


def _controller_setting(controller) -> tuple[dict[str, Any], Any]:
    """(the ``controller.class`` setting, an instance to fly as it is) of ``run``'s ``controller``."""
    if controller is None:
        return {}, None
    if isinstance(controller, str):
        load_controller_class(controller, "controller")  # refused here, by the argument's name
        return {"controller.class": controller}, None
    if inspect.isclass(controller):
        spec = f"{controller.__module__}:{controller.__qualname__}"
        try:
            found = load_class(spec, "controller")
        except ParameterError:
            found = None
        if found is not controller:
            raise ParameterError(
                f"controller = {controller!r}: the class cannot be found again by its name "
                f"{spec!r} (defined inside a function?); pass an instance instead"
            )
        load_controller_class(spec, "controller")
        return {"controller.class": spec}, None
    if callable(getattr(controller, "update", None)):
        return {}, controller
    raise ParameterError(
        f"controller = {controller!r} is invalid: must be a controller class, an instance (with "
        f'update(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt)) or "module:Class"'
    )


def run(
    scenario: str | Path | Scenario = "helix",
    *,
    controller=None,
    plant=None,
    settings: dict | None = None,
    out: str | Path | None = None,
    force: bool = False,
    progress: bool | None = None,
    title: str | None = None,
    subtitle: str = "",
    started=None,
    **overrides: Any,
) -> Run:
    """Fly a scenario in process (the compiled loop for the built-in controller, the Python
    loop for one of yours) and return its :class:`Run`.

    - ``scenario``: a packaged scenario's name (``helix``, ``infinity``, ``hover-gust``;
      ``acms scenario --help``), a scenario file, or a
      :class:`~acms_fmu.sim.scenario.Scenario` already built (then flown as it is: no
      settings, ``plant`` or ``controller`` class apply; ``acms simulate`` passes one).
    - ``controller``: the scenario's (None), ``"module:Class"``, a controller class (built as
      ``Class(nominal, **controller.options)``, as ``controller.class`` is) or an instance,
      flown as it is (it was built for its own model; ``controller.options`` do not apply).
      The interface: :mod:`acms_fmu.control.interfaces`.
    - ``plant``: the physical parameters: an :class:`~acms_fmu.model.params.ACMSParams`, a
      parameter file (as ``--params``), or a dict of overrides by dotted name
      (``{"arm.length": 0.6}``, m) or by section (``{"arm": {"length": 0.6}}``).
    - ``settings``: scenario keys by dotted name (``{"controller.adaptation": False}``), and
      ``**overrides`` the same as keywords, a dot written as a double underscore
      (``duration=5``, ``controller__adaptation=False``); values are Python's (lists for
      arrays).
    - ``out``: a folder for the run's files, as ``acms simulate --out`` writes them (one that
      holds an earlier run is refused unless ``force``); None writes nothing.
    - ``progress``: a progress bar (None: on a terminal only); False also keeps quiet the
      notice of a first run that compiles the model's kernels.
    - ``title``, ``subtitle``: the figures' (default: the scenario's name); ``started()``,
      if given, is called when stepping begins.

    A refused value raises :class:`~acms_fmu.validation.ParameterError` naming it. A run that
    diverged or was interrupted is returned too: ``Run.completed`` and
    ``metrics["status"]``, ``metrics["reason"]`` say so.
    """
    values = dict(settings or {})
    values.update({key.replace("__", "."): value for key, value in overrides.items()})
    plant_values, params_file = _plant_settings(plant)
    controller_values, instance = _controller_setting(controller)
    values.update(plant_values)
    values.update(controller_values)
    if isinstance(scenario, Scenario):
        if values or params_file is not None:
            raise ParameterError(
                f"scenario = {scenario.name!r} is already built: settings, plant and a controller "
                f"class apply to a scenario by name or file"
            )
        built = scenario
    else:
        built = load_scenario(
            str(scenario), [f"{key}={_toml(value, key)}" for key, value in values.items()], params_file
        )
    checked = None
    if instance is not None:
        label = f"{type(instance).__module__}:{type(instance).__qualname__}"
        built = replace(built, controller_class=label, controller_options={})
        checked = CheckedController(
            instance,
            built.nominal_params().rotors.count,
            "controller",
            Watchdog(built.controller_time_limit, "controller.time_limit"),
        )
    folder = None
    if out is not None:
        folder, _ = run_folder(out, out, force, names=("out =", "force=True"))
    rec, metrics = run_closed_loop(built, progress=progress, started=started, controller=checked)
    files = []
    if folder is not None:
        files = write_outputs(
            folder, rec, metrics, title or built.name, transient=built.transient, scenario=built, subtitle=subtitle
        )
    return Run(metrics, built.to_toml(), folder, files, table=rec.table)


def load_run(folder: str | Path) -> Run:
    """A run's folder (``acms simulate``, ``acms cosim``, :func:`run` with ``out``) as a
    :class:`Run`: its ``timeseries.csv``, ``metrics.json`` and ``scenario.toml`` (when there)."""
    folder = Path(folder)
    csv = folder / "timeseries.csv"
    if not csv.is_file():
        raise FileNotFoundError(f"{folder}: no timeseries.csv (not a run's folder)")
    metrics_file, scenario_file = folder / "metrics.json", folder / "scenario.toml"
    metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else {}
    scenario = scenario_file.read_text() if scenario_file.is_file() else ""
    return Run(
        metrics, scenario, folder, sorted(p for p in folder.iterdir() if p.is_file()), table=lambda: read_csv(csv)
    )


__all__ = ["Run", "load_run", "run"]

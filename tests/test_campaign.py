"""acms campaign: spec checks, the Dask driver on a LocalCluster of 2 workers and on a
separately started dask scheduler + worker, failed runs as rows, resume, and agreement
bit for bit with acms simulate."""

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from acms_fmu.cli import main
from acms_fmu.model.params import ParameterError
from acms_fmu.studies.campaign import (
    CONTROLLER_FMU_DIR,
    FINAL_COLUMNS,
    METRIC_COLUMNS,
    MODES,
    TIMING_COLUMNS,
    assignments,
    expand,
    flatten_metrics,
    load_spec,
    run_campaign,
    warm_up_worker,
)
from acms_fmu.sim.output import read_csv
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import run_closed_loop

pytest.importorskip("distributed")

SMALL = """\
scenario = "helix"
seed = 7
samples = 6
keep = "worst:2"
[set]
duration = 1.0
transient = 0.2
[factors]
"controller.adaptation" = { values = [true, false] }
"uncertainty.uav_mass_scale" = { values = [0.8, 1.2] }
"uncertainty.arm_mass_scale" = { uniform = [0.5, 1.5] }
"uncertainty.uav_inertia_scale" = { loguniform = [0.5, 2.0] }
"""


@pytest.fixture(scope="module")
def scheduler():
    """A LocalCluster of 2 single-threaded worker processes on 127.0.0.1, no dashboard."""
    from distributed import LocalCluster

    warm_up_worker()  # the compiled loop in the cache before the workers load it
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close(timeout=30)


def write(tmp_path, text, name="spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def table(out: Path) -> list[dict]:
    from acms_fmu.studies.campaign import _parse

    with open(out / "runs.csv", newline="") as fh:
        return [{k: _parse(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def comparable(d: dict) -> dict:
    return {k: d[k] for k in METRIC_COLUMNS + FINAL_COLUMNS if k not in TIMING_COLUMNS}


def simulated(metrics, rec) -> dict:
    row = flatten_metrics(metrics)
    row.update(zip(FINAL_COLUMNS, (float(v) for v in rec.raw[-1, rec.layout.xi : rec.layout.xi_dot + 8])))
    return comparable(row)


def test_small_campaign_matches_simulate_bit_for_bit(tmp_path, scheduler):
    spec_path = write(tmp_path, SMALL)
    out = tmp_path / "out"
    assert main(["campaign", str(spec_path), "--out", str(out), "--scheduler", scheduler, "--quiet"]) == 0
    spec = load_spec(spec_path)
    runs = expand(spec)
    assert len(runs) == 2 * 2 * 6
    rows = {r["run_id"]: r for r in table(out)}
    assert set(rows) == {r.run_id for r in runs}
    for run in runs:
        row = rows[run.run_id]
        assert row["status"] == "completed"
        for k, v in run.values.items():
            assert row[k] == v and type(row[k]) is type(v)
        rec, metrics = run_closed_loop(load_scenario("helix", assignments(spec, run.values)), progress=False)
        assert comparable(row) == simulated(metrics, rec), run.values
    for run in runs[:2]:  # and through the acms simulate command itself
        d = tmp_path / f"sim-{run.index}"
        sets = [a for s in assignments(spec, run.values) for a in ("--set", s)]
        assert main(["simulate", "helix", *sets, "--out", str(d), "--quiet", "--no-replay"]) == 0
        m = json.loads((d / "metrics.json").read_text())
        row = flatten_metrics(m)
        assert {k: row[k] for k in METRIC_COLUMNS if k not in TIMING_COLUMNS} == {
            k: rows[run.run_id][k] for k in METRIC_COLUMNS if k not in TIMING_COLUMNS
        }
    # the two worst by position error kept their time series, equal to the simulated ones
    worst = sorted(rows.values(), key=lambda r: r["position_rms_norm_m"], reverse=True)[:2]
    kept = sorted(p.name for p in (out / "runs").iterdir())
    assert kept == sorted(r["run_id"] for r in worst)
    run = next(r for r in runs if r.run_id == worst[0]["run_id"])
    rec, _ = run_closed_loop(load_scenario("helix", assignments(spec, run.values)), progress=False)
    series = read_csv(out / "runs" / run.run_id / "timeseries.csv")
    for name, col in rec.table().items():
        assert np.array_equal(series[name], col), name
    # the Parquet table holds the same rows; the summary and figures are there
    import pyarrow.parquet as pq

    pt = pq.read_table(out / "runs.parquet").to_pylist()
    assert {r["run_id"]: r["position_rms_norm_m"] for r in pt} == {k: r["position_rms_norm_m"] for k, r in rows.items()}
    summary = (out / "summary.md").read_text()
    assert "| metric | runs | p50 | p90 | p99 | max |" in summary and "`controller.adaptation` = false" in summary
    for png in ("distributions.png", "metrics_vs_factors.png", "heatmap.png"):  # a 2-factor grid
        assert (out / png).stat().st_size > 1000


def test_a_diverging_run_is_a_row_and_the_rest_complete(tmp_path, scheduler):
    spec = load_spec(
        write(
            tmp_path,
            """\
scenario = "helix"
[set]
duration = 1.0
"plant.arm.stop_stiffness" = 0.0
"plant.arm.max_bending" = 2.0
[factors]
"controller.bandwidth" = { values = [[4, 4, 4, 12, 12, 12, 6, 6], [4, 4, 4, 1000, 1000, 1000, 6, 6]] }
"transient" = { linspace = [0.0, 0.5, 2] }
""",
        )
    )
    result = run_campaign(
        spec, tmp_path / "out", scheduler=scheduler, progress=False, log=lambda *a: None, figures=False
    )
    rows = table(tmp_path / "out")
    assert result["runs"] == len(rows) == 4 and result["failed"] == 2
    for r in rows:
        diverging = r["controller.bandwidth"][3] == 1000
        assert r["status"] == ("diverged" if diverging else "completed")
        assert ("max_bending" in r["reason"]) if diverging else r["reason"] is None
        # 0.77 s with the default inertia (0.069, 0.070, 0.13); 0.65 s with Ixx, Iyy = 0.06, 0.065
        assert r["time_reached_s"] == (0.77 if diverging else 1.0)
    assert "Runs not completed (2" in (tmp_path / "out" / "summary.md").read_text()


def test_a_run_that_raises_is_a_failed_row_and_the_batch_goes_on():
    # what a worker does with a run whose scenario raises (here one the driver would have
    # refused: expand checks every scenario before anything runs, and mode = "fmu" with
    # missing FMUs is refused before the first run)
    from acms_fmu.studies.campaign import run_batch

    good = load_scenario("helix", ["duration=0.05"]).resolved()
    bad = {**good, "duration": -1.0}
    (row_bad, _), (row_good, _) = run_batch([("bad", bad, False), ("good", good, False)], "in-process", "fmus")
    assert row_bad["status"] == "failed" and "duration" in row_bad["reason"]
    assert row_good["status"] == "completed"


def test_an_interrupted_campaign_resumes_with_the_missing_runs_only(tmp_path, scheduler):
    spec = load_spec(write(tmp_path, SMALL.replace("samples = 6", "samples = 2").replace('"worst:2"', '"none"')))
    out = tmp_path / "out"
    first = run_campaign(spec, out, scheduler=scheduler, progress=False, log=lambda *a: None, figures=False)
    assert first["ran"] == 8
    full = {r["run_id"]: comparable(r) for r in table(out)}
    # an interruption: three rows written, the fourth cut mid-line
    lines = (out / "runs.csv").read_text().splitlines(keepends=True)
    (out / "runs.csv").write_text("".join(lines[:4]) + lines[4][:40])
    again = run_campaign(spec, out, scheduler=scheduler, progress=False, log=lambda *a: None, figures=False)
    assert again["ran"] == 5
    rows = table(out)
    assert len(rows) == 8 and {r["run_id"]: comparable(r) for r in rows} == full
    assert run_campaign(spec, out, scheduler=scheduler, progress=False, log=lambda *a: None, figures=False)["ran"] == 0


@pytest.mark.parametrize(
    "text,named",
    [
        ('scenario = "helix"\n[factors]\n"controller.gain" = { values = [1.0] }', "controller.gain"),
        ('scenario = "helix"\n[factors]\n"trajectory.radius" = { gaussian = [1.0, 0.1] }', "gaussian"),
        (
            'scenario = "helix"\nsamples = 3\n[factors]\n"uncertainty.uav_mass_scale" = { uniform = [1.5, 0.5] }',
            "factors.uncertainty.uav_mass_scale.uniform",
        ),
        (
            'scenario = "helix"\nsamples = 3\n[factors]\n"uncertainty.arm_mass_scale" = { loguniform = [0.0, 2.0] }',
            "factors.uncertainty.arm_mass_scale.loguniform",
        ),
        (
            'scenario = "helix"\n[factors]\n"uncertainty.uav_mass_scale" = { values = [1.0, -1.0] }',
            "uncertainty.uav_mass_scale",
        ),
        ('scenario = "helix"\n[factors]\n"uncertainty.uav_mass_scale" = { uniform = [0.5, 1.5] }', "samples"),
        ('scenario = "helix"\nworkers = 3', "workers"),
        ('scenario = "helix"\nkeep = "best:3"', "keep"),
        ('scenario = "helix"\nmode = "gpu"', "mode"),
        ('scenario = "helix"\n[set]\n"controller.adaptation" = "maybe"', "controller.adaptation"),
        # one factor spelled dotted and nested: TOML keeps both, and one would silently win
        (
            'scenario = "helix"\n[factors]\n"controller.adaptation" = { values = [true] }\n'
            "[factors.controller]\nadaptation = { values = [false] }",
            "factors.controller.adaptation",
        ),
        (
            'scenario = "helix"\n[set]\n"trajectory.radius" = 1.0\n[set.trajectory]\nradius = 2.0',
            "set.trajectory.radius",
        ),
        ('scenario = "helix"\n[factors]\n"uncertainty.uav_mass_scale" = {}', "factors.uncertainty.uav_mass_scale"),
        ('name = "x/../../../ESCAPED"\nscenario = "helix"', "name"),
        # 10^7 runs: refused before any is generated (it grew memory by 10 MB/s and ran nothing)
        ('scenario = "helix"\n[factors]\n"trajectory.radius" = { linspace = [0.5, 1.5, 10000000] }', "max_runs"),
        ('scenario = "helix"\nmax_runs = 0', "max_runs"),
    ],
)
def test_bad_specs_are_refused_naming_the_key(tmp_path, text, named, capsys):
    path = write(tmp_path, text)
    with pytest.raises(ParameterError, match=named.replace(".", r"\.")):
        expand(load_spec(path))
    assert main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # nothing ran


def _dask(*args) -> list[str]:
    exe = Path(sys.executable).with_name("dask")
    return [str(exe), *args] if exe.is_file() else [sys.executable, "-m", "dask", *args]


def test_a_campaign_on_a_separately_started_dask_scheduler_and_worker(tmp_path):
    warm_up_worker()
    info = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                _dask(
                    "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(info)
                ),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        deadline = time.monotonic() + 60
        while not info.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(
            subprocess.Popen(
                _dask(
                    "worker",
                    address,
                    "--host",
                    "127.0.0.1",
                    "--nthreads",
                    "1",
                    "--nworkers",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                ),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        from distributed import Client

        with Client(address, timeout=60) as c:
            c.wait_for_workers(1, timeout=60)
        spec = load_spec(
            write(
                tmp_path,
                'scenario = "helix"\n[set]\nduration = 0.5\n[factors]\n'
                '"uncertainty.uav_mass_scale" = { values = [0.8, 1.0, 1.2] }\n',
            )
        )
        result = run_campaign(
            spec, tmp_path / "out", scheduler=address, progress=False, log=lambda *a: None, figures=False
        )
        rows = table(tmp_path / "out")
        assert result["ran"] == len(rows) == 3 and all(r["status"] == "completed" for r in rows)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def test_help_and_docs_show_two_complete_specs_that_load(tmp_path, capsys):
    from acms_fmu.studies.campaign import EXAMPLE_GAINS, EXAMPLE_ROBUSTNESS, design, design_size

    readme = (Path(__file__).resolve().parents[1] / "docs" / "campaigns.md").read_text()
    with pytest.raises(SystemExit):
        main(["campaign", "--help"])
    shown = capsys.readouterr().out
    for text in (EXAMPLE_ROBUSTNESS, EXAMPLE_GAINS):
        assert text in readme and text in shown
    robustness = load_spec(write(tmp_path, EXAMPLE_ROBUSTNESS, "robustness.toml"))
    assert design_size(robustness) == len(list(design(robustness))) == 1000
    gains = expand(load_spec(write(tmp_path, EXAMPLE_GAINS, "gains.toml")))
    assert len(gains) == 6 and gains[0].scenario.uncertainty["uav_mass_scale"] == 1.2


def test_fmu_mode_reuses_one_master_per_worker_and_matches_cosim(tmp_path, scheduler, fmus):
    from distributed import Client

    from acms_fmu.cosim.run import run_cosim
    from acms_fmu.cosim.system import scenario_system

    spec = load_spec(
        write(
            tmp_path,
            f"""\
scenario = "helix"
mode = "fmu"
fmus = "{fmus}"
batch = 3
[set]
duration = 0.2
[factors]
"uncertainty.uav_mass_scale" = {{ values = [0.8, 1.0, 1.2] }}
""",
        )
    )
    result = run_campaign(
        spec, tmp_path / "out", scheduler=scheduler, progress=False, log=lambda *a: None, figures=False
    )
    rows = {r["run_id"]: r for r in table(tmp_path / "out")}
    assert result["ran"] == 3 and all(r["status"] == "completed" for r in rows.values())
    with Client(scheduler) as client:  # three runs, one task: one Master, extracted once, reset per run
        counts = client.run(lambda: len(__import__("acms_fmu.studies.campaign", fromlist=["_MASTERS"])._MASTERS))
    assert sorted(counts.values()) == [0, 1]
    for run in expand(spec):  # a fresh master per run (acms cosim) gives the same rows
        rec, metrics = run_cosim(
            scenario_system(run.scenario, fmus), run.scenario.step, run.scenario.transient, progress=False
        )
        assert comparable(rows[run.run_id]) == simulated(metrics, rec)


def test_ctrl_c_keeps_the_finished_runs_and_the_next_call_runs_the_rest(tmp_path, scheduler):
    import signal

    spec_path = write(
        tmp_path,
        """\
scenario = "helix"
seed = 1
samples = 40
batch = 1
[set]
duration = 20.0
[factors]
"uncertainty.uav_mass_scale" = { uniform = [0.8, 1.2] }
""",
    )
    out = tmp_path / "out"
    acms = Path(sys.executable).with_name("acms")
    proc = subprocess.Popen(
        [str(acms), "campaign", str(spec_path), "--out", str(out), "--scheduler", scheduler, "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "runs.csv").is_file() and len((out / "runs.csv").read_text().splitlines()) >= 4:
                break
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=60)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    done = len(table(out))
    assert proc.returncode == 130, err
    assert 3 <= done < 40
    again = run_campaign(
        load_spec(spec_path), out, scheduler=scheduler, progress=False, log=lambda *a: None, figures=False
    )
    assert again["ran"] == 40 - done and len(table(out)) == 40


def test_the_final_state_columns_follow_the_recorders_state_names():
    from acms_fmu.studies.campaign import STATE_NAMES
    from acms_fmu.sim.report import STATE

    assert tuple(STATE_NAMES) == tuple(STATE)


def test_a_large_design_runs_when_max_runs_allows_it():
    from acms_fmu.studies.campaign import CampaignSpec, Factor, design, design_size

    spec = CampaignSpec(
        path=Path("big.toml"),
        scenario="helix",
        max_runs=200_000,
        samples=10,
        factors=(
            Factor("trajectory.radius", "linspace", (0.5, 1.5, 20_000)),
            Factor("uncertainty.uav_mass_scale", "uniform", (0.5, 1.5)),
        ),
    )
    assert design_size(spec) == 200_000
    first = next(iter(design(spec)))  # generated lazily: the first run without the other 199,999
    assert set(first) == {"trajectory.radius", "uncertainty.uav_mass_scale"}


def _row(run_id: str) -> dict:
    return {"run_id": run_id, "index": 0, "status": "completed", "reason": "", "position_rms_norm_m": 0.5}


def test_resume_keeps_run_ids_as_text_and_refuses_or_drops_foreign_rows(tmp_path):
    from acms_fmu.studies.campaign import ResultTable

    # a hash that reads as a number: 1e51234567890123 parsed as a float is inf, and the run ran again
    ids = ["1e51234567890123", "00000000000000aa", "0123456789abcdef"]
    t0 = ResultTable(tmp_path, [], ids, log=lambda *a: None)
    t0.add([_row(i) for i in ids])
    with open(tmp_path / "runs.csv", "a") as fh:
        fh.write(open(tmp_path / "runs.csv").read().splitlines()[1] + "\n")  # a repeated row
        fh.write("ffffffffffffffff,0,completed" + "," * (len(t0.columns) - 3) + "\n")  # a run of another spec
        fh.write("garbage,,,\n")  # not a row of this table
        fh.write("0123456789abcdef,0,compl")  # cut by an interruption: dropped without a word
    # another spec's row: refused naming the folder and --force, the table untouched
    before = (tmp_path / "runs.csv").read_bytes()
    with pytest.raises(ParameterError, match="--force") as refused:
        ResultTable(tmp_path, [], ids, log=lambda *a: None)
    assert str(tmp_path) in str(refused.value) and "1 run(s)" in str(refused.value)
    assert (tmp_path / "runs.csv").read_bytes() == before
    warnings = []
    t = ResultTable(tmp_path, [], ids, log=warnings.append, force=True)
    assert t.done() == set(ids)
    assert warnings and "2 row(s) of other runs" in warnings[0] and "1 repeated row(s)" in warnings[0]
    t.write_parquet()
    import pyarrow.parquet as pq

    with open(tmp_path / "runs.csv", newline="") as fh:
        csv_ids = [r["run_id"] for r in csv.DictReader(fh)]
    assert sorted(csv_ids) == sorted(ids) == sorted(pq.read_table(tmp_path / "runs.parquet")["run_id"].to_pylist())


def test_a_campaign_into_another_specs_folder_is_refused_naming_force(tmp_path, capsys):
    from acms_fmu.studies.campaign import ResultTable

    out = tmp_path / "out"
    out.mkdir()
    ResultTable(out, [], ["ffffffffffffffff"], log=lambda *a: None).add([_row("ffffffffffffffff")])
    before = (out / "runs.csv").read_bytes()
    path = write(tmp_path, 'scenario = "helix"\n[set]\nduration = 0.1\n')
    assert main(["campaign", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "--force" in err and "another spec" in err
    listing = sorted(p.name for p in out.iterdir())
    assert (out / "runs.csv").read_bytes() == before and listing == ["runs.csv", "runs.parquet"]


def test_a_runs_csv_that_cannot_be_read_runs_again_with_a_warning(tmp_path):
    from acms_fmu.studies.campaign import ResultTable

    (tmp_path / "runs.csv").write_text("run_id,status\n" + "x" * (2 << 20) + ",completed\n")  # a 2 MB cell
    warnings = []
    t = ResultTable(tmp_path, [], ["0123456789abcdef"], log=warnings.append)
    assert t.done() == set() and "cannot be read" in warnings[0]


def test_fmu_mode_with_missing_fmus_is_refused_before_anything_runs(tmp_path, capsys):
    path = write(tmp_path, 'scenario = "helix"\nmode = "fmu"\nfmus = "nowhere"\n[set]\nduration = 0.1\n')
    with pytest.raises(ParameterError, match="FMUs not built"):
        run_campaign(load_spec(path), tmp_path / "out", log=lambda *a: None)
    assert main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "FMUs not built" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_finished_campaign_starts_no_cluster(tmp_path, scheduler, monkeypatch):
    import acms_fmu.studies.campaign as campaign

    spec = load_spec(write(tmp_path, SMALL.replace("samples = 6", "samples = 1")))
    out = tmp_path / "out"
    assert run_campaign(spec, out, scheduler=scheduler, progress=False, log=lambda *a: None, figures=False)["ran"] == 4

    def no_cluster(*args, **kwargs):
        raise AssertionError("a cluster was started for a campaign with nothing left to run")

    monkeypatch.setattr(campaign, "start_client", no_cluster)
    assert run_campaign(spec, out, progress=False, log=lambda *a: None, figures=False)["ran"] == 0
    # the worst runs' series are what keep asks for: one missing is run again (on a cluster)
    kept = sorted((out / "runs").iterdir())
    assert len(kept) == 2
    import shutil

    shutil.rmtree(kept[0])
    with pytest.raises(AssertionError, match="a cluster was started"):
        run_campaign(spec, out, progress=False, log=lambda *a: None, figures=False)


def test_the_heat_map_marks_failed_cells_instead_of_dropping_them(tmp_path):
    # a grid column where every run diverged vanished from heatmap.png
    from matplotlib.image import imread

    from acms_fmu.studies.campaign import CampaignSpec, Factor
    from acms_fmu.studies.campaign_report import write_report

    spec = CampaignSpec(
        path=tmp_path / "gains.toml",
        scenario="helix",
        factors=(
            Factor("controller.bandwidth_scale", "values", (0.5, 1.0, 4.0)),
            Factor("uncertainty.uav_mass_scale", "values", (1.0, 1.2)),
        ),
    )
    rows = []
    for i, (a, m) in enumerate((a, m) for a in (0.5, 1.0, 4.0) for m in (1.0, 1.2)):
        ok = a != 4.0  # the fast column diverges
        rows.append(
            {
                "run_id": f"{i:016x}",
                "status": "completed" if ok else "diverged",
                "reason": "",
                "controller.bandwidth_scale": a,
                "uncertainty.uav_mass_scale": m,
                "position_rms_norm_m": 0.01 * (i + 1) if ok else None,
            }
        )
    paths = write_report(tmp_path, rows, spec, figures=True)
    heat = next(p for p in paths if p.name == "heatmap.png")
    px = imread(heat)[..., :3]
    grey = np.all(np.abs(px - 0.85) < 0.02, axis=-1)
    crimson = (px[..., 0] > 0.7) & (px[..., 1] < 0.3) & (px[..., 2] < 0.35)
    assert grey.sum() > 500 and crimson.sum() > 20  # the failed cells drawn grey and labelled


OWN_CONTROLLER = """\
scenario = "helix"
mode = "{mode}"
fmus = "{fmus}"
batch = 2                       # one task: both option values' FMUs in one worker process
[set]
duration = 0.5
"controller.class" = "examples.pd_controller:PDController"
[factors]
"controller.options.damping_ratio" = {{ values = [0.7, 1.0] }}
"""


def test_a_controller_class_of_ones_own_runs_in_process_and_as_its_fmu(tmp_path, scheduler, fmus):
    """A spec naming a user's controller class, one of its options a factor: in process it runs
    as acms simulate does; in FMU mode the campaign builds one controller FMU per option value
    (acms build-controller-fmu) and the master drives it with the plant and reference FMUs
    (both FMUs in one worker process, a master each). The rows agree within the issue's FMU bound 1e-9,
    and the option reaches each FMU (the two values give other rows)."""
    rows = {}
    for mode in MODES:
        spec = load_spec(write(tmp_path, OWN_CONTROLLER.format(mode=mode, fmus=fmus), f"{mode}.toml"))
        result = run_campaign(
            spec, tmp_path / mode, scheduler=scheduler, progress=False, log=lambda *a: None, figures=False
        )
        assert result["ran"] == 2 and result["failed"] == 0
        rows[mode] = {r["controller.options.damping_ratio"]: r for r in table(tmp_path / mode)}
    built = sorted(p.name for p in (tmp_path / "fmu" / CONTROLLER_FMU_DIR).iterdir())
    assert len(built) == 2 and all(name.startswith("pd_controller.PDController-") for name in built)
    assert not (tmp_path / "in-process" / CONTROLLER_FMU_DIR).exists()
    for ratio in (0.7, 1.0):
        fmu, own = comparable(rows["fmu"][ratio]), comparable(rows["in-process"][ratio])
        assert [k for k, v in fmu.items() if v is None] == [k for k, v in own.items() if v is None]
        worst = max(abs(fmu[k] - own[k]) for k in own if own[k] is not None)
        assert worst < 1e-9, (ratio, worst)
    a, b = (comparable(rows["fmu"][r]) for r in (0.7, 1.0))
    assert abs(a["position_rms_norm_m"] - b["position_rms_norm_m"]) > 1e-3 * a["position_rms_norm_m"]


def test_a_kept_series_has_the_columns_simulate_writes(tmp_path):
    """A run with contact surfaces keeps its contact columns (derived from the state, as
    acms simulate derives them), equal to simulate's."""
    from acms_fmu.studies.campaign import _write_series, run_batch

    spec = load_spec(
        write(
            tmp_path,
            'scenario = "helix"\nkeep = "all"\n[set]\nduration = 0.2\n'
            '"world.surfaces" = [{ kind = "plane", center = [0.0, 0.0, -2.0], '
            "normal = [0.0, 0.0, 1.0] }]  # clear of the tip\n",
        )
    )
    (run,) = expand(spec)
    ((row, raw),) = run_batch([(run.run_id, run.resolved, True)], "in-process", "fmus")
    series = read_csv(_write_series(tmp_path, run, row, raw) / "timeseries.csv")
    simulated_table = run_closed_loop(run.scenario, progress=False)[0].table()
    assert list(series) == list(simulated_table) and "contact_fz" in series
    assert all(np.array_equal(series[k], simulated_table[k]) for k in series)


def test_the_dashboard_is_served_only_when_bokeh_is_there():
    # without bokeh Dask's dashboard address answered 404: no dashboard, and no address printed
    import importlib.util

    import urllib.error
    import urllib.request

    from acms_fmu.studies.campaign import dashboard_link, start_client

    client, cluster = start_client(workers=1, dashboard=True)
    try:
        link = dashboard_link(client, cluster)
        assert (link is not None) == (importlib.util.find_spec("bokeh") is not None)
        if link is not None:  # it serves the page it names
            assert urllib.request.urlopen(link, timeout=30).status == 200
        else:  # what the campaign printed before: the scheduler's port, 404
            with pytest.raises(urllib.error.HTTPError, match="404"):
                urllib.request.urlopen(client.dashboard_link, timeout=30)
    finally:
        client.close()
        cluster.close()

"""The examples are installed with the package (acms_fmu.examples): acms examples lists and
copies them, the copied PD controller flies from the folder it was copied to, and the
notebook runs in a Jupyter kernel (issue #24)."""

import json
from pathlib import Path

import pytest

from acms_fmu.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(
    p.name
    for p in (ROOT / "examples").iterdir()
    if p.suffix in (".py", ".toml", ".ipynb") and not p.name.startswith("_")
)


def test_acms_examples_lists_and_copies_every_example(tmp_path, monkeypatch, capsys):
    assert main(["examples"]) == 0
    listed = capsys.readouterr().out
    assert all(f"  {name}  " in listed for name in SHIPPED), listed
    assert "A PD controller with gravity compensation" in listed
    assert main(["examples", "--copy", str(tmp_path / "mine")]) == 0
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == SHIPPED
    (tmp_path / "mine" / "pd_controller.py").write_text("# my edits\n")
    assert main(["examples", "--copy", str(tmp_path / "mine")]) == 2  # nothing replaced unless --force
    assert "--force" in capsys.readouterr().err
    assert (tmp_path / "mine" / "pd_controller.py").read_text() == "# my edits\n"
    assert main(["examples", "--copy", str(tmp_path / "mine"), "--force"]) == 0
    assert (tmp_path / "mine" / "pd_controller.py").read_bytes() == (
        ROOT / "examples" / "pd_controller.py"
    ).read_bytes()
    # the copied controller flies from where it was copied, as the command says
    monkeypatch.chdir(tmp_path / "mine")
    assert (
        main(
            [
                "simulate",
                "helix",
                "--duration",
                "0.2",
                "--controller",
                "pd_controller:PDController",
                "--quiet",
                "--no-replay",
            ]
        )
        == 0
    )
    assert (
        json.loads((tmp_path / "mine" / "out" / "helix" / "metrics.json").read_text())["controller"]
        == "pd_controller:PDController"
    )


def test_the_installed_pd_controller_is_found_by_its_package_name():
    from acms_fmu.control.interfaces import load_controller_class

    cls = load_controller_class("acms_fmu.examples.pd_controller:PDController")
    assert cls.__name__ == "PDController"


def test_the_notebook_runs_in_a_jupyter_kernel(tmp_path):
    """nbclient executes it in an IPython kernel (over IPC: nothing listens on a port), every
    cell without an error; its last cell flies the installed PD controller."""
    nbformat = pytest.importorskip("nbformat", reason="the test extra: pip install -e '.[test]'")
    nbclient = pytest.importorskip("nbclient", reason="the test extra: pip install -e '.[test]'")
    from jupyter_client import KernelManager

    notebook = nbformat.read(ROOT / "examples" / "first_flight.ipynb", as_version=4)
    nbformat.validate(notebook)
    kernel = KernelManager(kernel_name="python3", transport="ipc", ip=str(tmp_path / "kernel"))
    nbclient.NotebookClient(notebook, km=kernel, timeout=600, resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    assert outputs[-1].data["text/plain"].startswith("(True, [")  # pd.completed, its position errors

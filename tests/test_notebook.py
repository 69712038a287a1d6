"""The linear-vs-nonlinear notebook runs top to bottom headless, as CI runs it, and saves its figure."""

from pathlib import Path

import nbformat
from nbclient import NotebookClient

from flightval import runfolder

NOTEBOOK = Path(__file__).resolve().parent.parent / "notebooks" / "linear_vs_nonlinear.ipynb"


def _outputs(notebook) -> str:
    texts = []
    for cell in notebook.cells:
        for output in cell.get("outputs", []):
            texts.append(output.get("text", ""))
            texts.extend(str(value) for value in output.get("data", {}).values())
    return "\n".join(texts)


def test_the_notebook_runs_headless_and_saves_its_heading_figure(tmp_path, monkeypatch):
    # a short MILP time limit keeps this test to a few tens of seconds; the run goes to tmp_path.
    # No MPLBACKEND: the notebook and flightval draw on Figure objects, with no pyplot or display
    monkeypatch.setenv("FLIGHTVAL_TIME_LIMIT", "10")
    monkeypatch.setenv("FLIGHTVAL_RUNS_DIR", str(tmp_path / "runs"))
    monkeypatch.delenv("FLIGHTVAL_RUN_DIR", raising=False)
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    # raises CellExecutionError, with the cell and its traceback, if any cell fails
    NotebookClient(notebook, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    (folder,) = (tmp_path / "runs").iterdir()
    run = runfolder.read_run(folder)  # complete, and validated by the notebook
    assert run.solved == ("constraints", "mld-paper") and run.validation()["errors"] == []
    stem = runfolder.FIGURES["notebook"]["heading"]
    for suffix in (".png", ".pdf"):
        assert (folder / f"{stem}{suffix}").stat().st_size > 10_000
    text = _outputs(notebook)
    assert "Ψ(tf) JSBSim" in text and "saturation as constraints" in text and "Against the paper" in text
    assert "The objective asked for, minimize psi(tf):" in text and "| psi(tf) deg JSBSim |" in text

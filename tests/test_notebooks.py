"""Every notebook under notebooks/ runs top to bottom in a fresh kernel.

The notebooks are saved without outputs, so this is the only place their code is checked.
``TOOLKIT_QUICK=1`` shortens their simulations to a few seconds.
"""
from __future__ import annotations

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
kernelspec = pytest.importorskip("jupyter_client.kernelspec")

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
KERNEL = "python3"


def _images(nb) -> int:
    """Number of PNG images among the code cells' outputs."""
    return sum("image/png" in out.get("data", {})
               for cell in nb.cells if cell.cell_type == "code"
               for out in cell.get("outputs", []))


def test_notebooks_exist():
    # An empty glob would silently parametrise nothing below.
    assert NOTEBOOKS, f"no notebooks found in {NOTEBOOK_DIR}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    if KERNEL not in kernelspec.find_kernel_specs():
        pytest.fail(f"Jupyter kernel spec {KERNEL!r} not found; install ipykernel in this "
                    "environment (pip install ipykernel, which ships the python3 kernel spec), "
                    "or register it once with: python -m ipykernel install --user")
    # The kernel inherits os.environ, so this must be set before it starts.
    monkeypatch.setenv("TOOLKIT_QUICK", "1")
    nb = nbformat.read(path, as_version=4)
    assert not any(cell.get("outputs") for cell in nb.cells if cell.cell_type == "code"), \
        f"{path.name} is saved with outputs; clear them before committing"

    # The kernel's working directory is tmp_path, so whatever a notebook writes stays out of
    # the repository. A failing cell raises CellExecutionError with the cell and traceback.
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name=KERNEL,
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()

    errors = [out for cell in nb.cells if cell.cell_type == "code"
              for out in cell.outputs if out.output_type == "error"]
    assert not errors, f"{path.name}: {errors[0].ename}: {errors[0].evalue}"
    if path.name == "01_quickstart.ipynb":
        assert _images(nb) >= 1, "the quickstart produced no plots (no image/png output)"

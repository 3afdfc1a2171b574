"""Every notebook under notebooks/ runs top to bottom in a fresh kernel, and is stored with the
outputs of its current code.

``TOOLKIT_QUICK=1`` shortens their simulations to a few seconds. The stored outputs come from
``python notebooks/refresh_outputs.py`` (quick mode), which records a hash of the code cells:
a cell edited without refreshing the outputs fails here.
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


def _source_sha256(nb) -> str:
    import importlib.util
    spec = importlib.util.spec_from_file_location("refresh_outputs",
                                                  NOTEBOOK_DIR / "refresh_outputs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.source_sha256(nb)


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
    stored = nb.metadata.get("toolkit", {}).get("source_sha256")
    assert stored == _source_sha256(nb), \
        f"{path.name}: its stored outputs are not of its current code; run " \
        f"python notebooks/refresh_outputs.py {path.name}"
    assert not [out for cell in nb.cells if cell.cell_type == "code"
                for out in cell.get("outputs", []) if out.get("output_type") == "error"], \
        f"{path.name} is stored with an error output"
    for cell in nb.cells:                     # run from scratch, not on the stored outputs
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None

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

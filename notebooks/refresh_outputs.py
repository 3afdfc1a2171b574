"""Run every notebook in quick mode and store it with its outputs, so that it reads on the
repository with its tables and plots.

Each notebook records the SHA-256 of its code cells' sources in its metadata
(``toolkit.source_sha256``); ``tests/test_notebooks.py`` fails when a cell was edited without
running this script again, or when a stored output is an error.

Usage::

    python notebooks/refresh_outputs.py              # all of them (a few minutes)
    python notebooks/refresh_outputs.py 01_quickstart.ipynb
"""
from __future__ import annotations

import argparse
import hashlib
import os
import re
import sys
import tempfile
from pathlib import Path

import nbclient
import nbformat

HERE = Path(__file__).resolve().parent
KERNEL = "python3"
#: A progress bar's line (tqdm): worth watching live, noise in a stored notebook.
_PROGRESS = re.compile(r"\d+%\|")


def source_sha256(nb) -> str:
    """SHA-256 of the notebook's code cells' sources, in order."""
    digest = hashlib.sha256()
    for cell in nb.cells:
        if cell.cell_type == "code":
            digest.update(cell.source.encode() + b"\0")
    return digest.hexdigest()


def refresh(path: Path) -> None:
    """Execute ``path`` in a fresh kernel in quick mode and write it back with its outputs."""
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    os.environ["TOOLKIT_QUICK"] = "1"          # the kernel inherits it
    with tempfile.TemporaryDirectory() as work:     # whatever the notebook writes stays out
        nbclient.NotebookClient(nb, timeout=900, kernel_name=KERNEL,
                                resources={"metadata": {"path": work}}).execute()
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = [out for out in cell.outputs
                            if not (out.output_type == "stream" and out.name == "stderr"
                                    and (_PROGRESS.search(out.text) or not out.text.strip()
                                         or "TqdmWarning" in out.text))]
    nb.metadata.setdefault("toolkit", {})["source_sha256"] = source_sha256(nb)
    nb.metadata["toolkit"]["outputs"] = "quick mode (TOOLKIT_QUICK=1)"
    nbformat.write(nb, path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="notebook file names (default: all)")
    args = parser.parse_args(argv)
    paths = [HERE / n for n in args.names] if args.names else sorted(HERE.glob("*.ipynb"))
    for path in paths:
        print(f"running {path.name} ...", flush=True)
        refresh(path)
        print(f"  wrote {path.name} ({path.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

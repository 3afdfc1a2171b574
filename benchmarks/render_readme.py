"""Render ``benchmarks/README.md`` from the results files, so a figure cannot drift from its run.

Every measured table of the project is one results file, ``benchmarks/results/<name>.json``:
the figures, the command that gives them and where they come from. This script joins them,
in the order of their ``order`` field, into the ``{{measured}}`` line of
``benchmarks/README.in.md`` and writes ``benchmarks/README.md``. ``tests/test_docs.py`` fails
when ``README.md`` is not this rendering, so a figure edited by hand in ``README.md`` fails the
test: edit the results file (or rerun its benchmark), then run this script.

Usage::

    python benchmarks/render_readme.py            # write benchmarks/README.md
    python benchmarks/render_readme.py --check    # exit 1 if it is not up to date

A results file (format ``hvac-toolkit/benchmark-results``, version 1) holds:

- ``name`` (the file's stem), ``order`` (a number: position in the README), ``section`` (the
  heading it goes under), ``title`` (the lead of its paragraph);
- ``command``: the command line that gives the figures, run from the repository root;
- ``provenance``: ``source`` (how the figures got here: ``"written by <command>"``, or
  ``"transcribed from the README of <commit>, ..."`` for figures measured before this format
  existed), and, where known, ``measured`` (date), ``machine`` (machine and load) and
  ``commit`` (the code that was measured);
- ``description`` (Markdown before the table), ``table`` (``columns``: list of names;
  ``rows``: list of lists of cells, strings or numbers; optional ``formats``: column name →
  Python format spec for numeric cells), ``notes`` (Markdown after the table), and
  optionally ``section_intro`` (Markdown under the section's heading, read from the first
  file of a section).

Benchmark scripts write these files with :func:`write_results`.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import subprocess
import sys
import textwrap
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS_DIR = HERE / "results"
TEMPLATE = HERE / "README.in.md"
README = HERE / "README.md"
FORMAT = "hvac-toolkit/benchmark-results"
VERSION = 1
MARKER = "{{measured}}"
WIDTH = 96                 # rendered paragraphs are wrapped at this width
REQUIRED = ("name", "order", "section", "title", "command", "provenance", "table")

__all__ = ["write_results", "load_results", "render", "machine_note", "code_commit",
           "cpu_ticks", "steal_share",
           "RESULTS_DIR", "README"]


# ---------------------------------------------------------------------------- writing
def code_commit(root: Path = HERE.parent) -> str:
    """The checkout's commit, with ``" + uncommitted changes"`` when the tree is dirty."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, check=True,
                              capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, check=True, capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return head + (" + uncommitted changes" if dirty.strip() else "")


def machine_note() -> str:
    """CPU count, platform and the load average now: what the timings depend on."""
    note = f"{os.cpu_count()} CPUs, {platform.system()} {platform.machine()}, " \
           f"Python {platform.python_version()}"
    if hasattr(os, "getloadavg"):
        note += f", load average {os.getloadavg()[0]:.2f} at the end"
    return note


def cpu_ticks() -> tuple | None:
    """``(busy, steal, total)`` CPU ticks of the whole machine since boot (``/proc/stat``;
    None where there is none): two readings give the share of a run's CPU time that the
    hypervisor gave to other machines, which no load average shows."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + fields[4]
    steal = fields[7] if len(fields) > 7 else 0
    return sum(fields[:8]) - idle - steal, steal, sum(fields[:8])


def steal_share(start: tuple | None, end: tuple | None) -> float:
    """Share of the CPU time between two :func:`cpu_ticks` readings that was stolen, of the
    busy and stolen time together (NaN without readings)."""
    if start is None or end is None:
        return math.nan
    busy, steal = end[0] - start[0], end[1] - start[1]
    return steal / (busy + steal) if busy + steal > 0 else 0.0


def write_results(name: str, *, order: float, section: str, title: str, command: str,
                  columns, rows, formats=None, description: str = "", notes: str = "",
                  section_intro: str = "", source: str | None = None,
                  path: str | os.PathLike | None = None,
                  started: _dt.datetime | None = None) -> Path:
    """Write the results file ``name`` (``benchmarks/results/<name>.json`` unless ``path``).

    ``command`` is the command line that produced the figures; the provenance (date, machine
    and load, commit) is filled in here; ``source`` (default: written by that command) says what
    wrote the file. Cells are strings or numbers; ``formats`` maps a
    column to the format spec its numbers are rendered with.
    """
    columns = list(columns)
    rows = [[_plain(c) for c in row] for row in rows]
    if any(len(r) != len(columns) for r in rows):
        raise ValueError(f"results {name!r}: every row needs {len(columns)} cells")
    now = _dt.datetime.now(_dt.timezone.utc)
    data = {
        "format": FORMAT, "version": VERSION, "name": name, "order": order,
        "section": section, "title": title, "command": command,
        "provenance": {
            "source": source or "written by that command (its `--results` option)",
            "measured": (started or now).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": machine_note(),
            "commit": code_commit(),
        },
        "description": description,
        "table": {"columns": columns, "rows": rows, **({"formats": dict(formats)}
                                                        if formats else {})},
        "notes": notes,
    }
    if section_intro:
        data["section_intro"] = section_intro
    out = Path(path) if path is not None else RESULTS_DIR / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    print(f"wrote {out}; now run: python benchmarks/render_readme.py")
    return out


def _plain(cell):
    """A JSON-safe cell: numpy scalars to Python numbers, NaN to None."""
    if hasattr(cell, "item") and not isinstance(cell, (str, bytes)):
        cell = cell.item()
    if isinstance(cell, float) and not math.isfinite(cell):
        return None
    return cell


# ---------------------------------------------------------------------------- reading
def load_results(directory: Path = RESULTS_DIR) -> list[dict]:
    """Every results file in ``directory``, checked, sorted by ``order`` then name."""
    results = []
    for path in sorted(Path(directory).glob("*.json")):
        data = json.loads(path.read_text(encoding="utf-8"))
        problems = check(data, path.stem)
        if problems:
            raise ValueError(f"{path}: " + "; ".join(problems))
        results.append(data)
    return sorted(results, key=lambda d: (d["order"], d["name"]))


def check(data: dict, stem: str) -> list[str]:
    """What is wrong with one results file (an empty list when nothing is)."""
    problems = []
    if data.get("format") != FORMAT or data.get("version") != VERSION:
        problems.append(f"format must be {FORMAT!r} version {VERSION}")
    problems += [f"missing {key!r}" for key in REQUIRED if key not in data]
    if problems:
        return problems
    if data["name"] != stem:
        problems.append(f"name {data['name']!r} is not the file's stem {stem!r}")
    if not str(data["command"]).strip():
        problems.append("the command is empty: name the command that gives the figures")
    if not str(data["provenance"].get("source", "")).strip():
        problems.append("provenance has no source")
    table = data["table"]
    columns, rows = table.get("columns", []), table.get("rows", [])
    if not columns:
        problems.append("the table has no columns")
    problems += [f"row {i} has {len(r)} cells for {len(columns)} columns"
                 for i, r in enumerate(rows) if len(r) != len(columns)]
    problems += [f"format for unknown column {c!r}" for c in table.get("formats", {})
                 if c not in columns]
    return problems


# ---------------------------------------------------------------------------- rendering
def _cell(value, spec: str | None) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        text = str(value)
    elif spec:
        text = format(value, spec)
    else:
        text = repr(value) if isinstance(value, float) else str(value)
    return text.replace("|", "\\|").replace("\n", " ")


def render_table(table: dict) -> list[str]:
    columns, formats = table["columns"], table.get("formats", {})
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in table["rows"]:
        lines.append("| " + " | ".join(_cell(v, formats.get(c)) for c, v in zip(columns, row))
                     + " |")
    return lines


def _wrap(text: str) -> list[str]:
    """``text`` wrapped at :data:`WIDTH`, never inside a `code span`."""
    pieces = text.split("`")
    pieces[1::2] = [p.replace(" ", "\0") for p in pieces[1::2]]
    lines = textwrap.wrap("`".join(pieces), width=WIDTH, break_long_words=False,
                          break_on_hyphens=False)
    return [line.replace("\0", " ") for line in lines]


def render_provenance(data: dict) -> str:
    prov = data["provenance"]
    parts = [prov["source"]]
    for key, label in (("measured", "measured"), ("machine", "machine"), ("commit", "code")):
        if prov.get(key):
            parts.append(f"{label}: {prov[key]}")
    return f"Command: `{data['command']}`. Source: " + "; ".join(parts) + "."


def render_result(data: dict) -> list[str]:
    lead = f"**{data['title']}.**"
    description = data.get("description", "").strip()
    lines = _wrap(f"{lead} {description}" if description else lead)
    lines.append("")
    lines += render_table(data["table"])
    lines.append("")
    lines += _wrap(render_provenance(data))
    notes = data.get("notes", "").strip()
    if notes:
        lines += ["", notes]
    return lines


def render_measured(results: list[dict]) -> str:
    lines, section = [], None
    for data in results:
        if data["section"] != section:
            section = data["section"]
            lines += [f"### {section}", ""]
            intro = data.get("section_intro", "").strip()
            for paragraph in intro.split("\n\n") if intro else ():
                lines += _wrap(" ".join(paragraph.split())) + [""]
        lines += render_result(data)
        lines.append("")
    return "\n".join(lines).rstrip("\n")


def render(directory: Path = RESULTS_DIR, template: Path = TEMPLATE) -> str:
    """The text of ``benchmarks/README.md`` for the results files in ``directory``."""
    text = Path(template).read_text(encoding="utf-8")
    if text.count(MARKER) != 1:
        raise ValueError(f"{template} must hold the line {MARKER} exactly once")
    return text.replace(MARKER, render_measured(load_results(directory)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="do not write; exit 1 if benchmarks/README.md is not up to date")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = README.read_text(encoding="utf-8") if README.exists() else ""
        if current != text:
            print(f"{README} is not the rendering of {RESULTS_DIR}: run "
                  "python benchmarks/render_readme.py", file=sys.stderr)
            return 1
        return 0
    README.write_text(text, encoding="utf-8")
    print(f"wrote {README} from {len(load_results())} results files")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

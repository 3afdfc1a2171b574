"""The docs stay true: measured figures come from their results files, commands and links hold.

- ``benchmarks/README.md`` is exactly the rendering of ``benchmarks/results/*.json`` by
  ``benchmarks/render_readme.py``, so a figure edited by hand (or a results file changed
  without rendering) fails here; every results file names the command that gives its figures
  and where they come from.
- The README's test command is the one ``.ci/run`` runs, and its setup installs what CI
  installs.
- Relative links and their ``#anchors`` in the project's Markdown files resolve.
- No code or doc cites ``FACTS.md``, which is not in the repository.
"""
from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest

import controllers
import plants

ROOT = Path(__file__).resolve().parent.parent
DOCS = ("README.md", "ARCHITECTURE.md", "docs/guide.md", "benchmarks/README.md")
README_MAX_LINES = 210


def _renderer():
    spec = importlib.util.spec_from_file_location("render_readme",
                                                  ROOT / "benchmarks" / "render_readme.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_benchmarks_readme_is_the_rendering_of_the_results_files():
    render = _renderer()
    expected = render.render()
    actual = (ROOT / "benchmarks" / "README.md").read_text(encoding="utf-8")
    assert actual == expected, (
        "benchmarks/README.md differs from the rendering of benchmarks/results/*.json: edit "
        "the results file (or rerun its benchmark with --results), not the README, then run "
        "python benchmarks/render_readme.py")


def test_every_results_file_names_its_command_and_source():
    render = _renderer()
    paths = sorted((ROOT / "benchmarks" / "results").glob("*.json"))
    assert paths, "no results files"
    for path in paths:
        data = json.loads(path.read_text(encoding="utf-8"))
        assert render.check(data, path.stem) == [], path.name
        command = data["command"].strip()
        assert command.startswith(("python ", "toolkit ", "TOOLKIT_QUICK=")), (path.name, command)
        source = data["provenance"]["source"]
        assert source.startswith(("written by", "transcribed from")), (path.name, source)


def test_a_figure_edited_by_hand_fails(tmp_path):
    render = _renderer()
    results = tmp_path / "results"
    results.mkdir()
    src = ROOT / "benchmarks" / "results" / "main_job.json"
    data = json.loads(src.read_text(encoding="utf-8"))
    (results / "main_job.json").write_text(json.dumps(data), encoding="utf-8")
    template = tmp_path / "README.in.md"
    template.write_text("# t\n\n{{measured}}\n", encoding="utf-8")
    text = render.render(results, template)
    assert "Command: `toolkit compare`" in text
    data["table"]["rows"][0][1] += 1.0                  # a figure changed in the file...
    (results / "main_job.json").write_text(json.dumps(data), encoding="utf-8")
    assert render.render(results, template) != text     # ...changes the rendering
    del data["command"]
    (results / "main_job.json").write_text(json.dumps(data), encoding="utf-8")
    with pytest.raises(ValueError, match="missing 'command'"):
        render.render(results, template)


def test_results_files_round_trip_through_write_results(tmp_path):
    render = _renderer()
    path = render.write_results("demo", order=1, section="S", title="T", command="python x.py",
                                columns=("a", "b"), rows=[["x", 1.23456]], formats={"b": ".2f"},
                                path=tmp_path / "demo.json")
    data = json.loads(path.read_text(encoding="utf-8"))
    assert render.check(data, "demo") == []
    assert data["provenance"]["commit"] and data["provenance"]["machine"]
    assert "| x | 1.23 |" in "\n".join(render.render_result(data))


def _fenced_commands(text: str, lead: str) -> list[str]:
    """The lines of the first ```bash block after the line that starts with ``lead``."""
    start = text.index(lead)
    block = re.search(r"```bash\n(.*?)```", text[start:], re.S)
    return [line.strip() for line in block.group(1).splitlines() if line.strip()]


def test_ci_runs_the_readmes_test_command_and_installs_its_setup():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    ci_lines = [line.strip() for line in ci.splitlines()
                if line.strip() and not line.lstrip().startswith("#")]
    assert _fenced_commands(readme, "The tests") == [ci_lines[-1]]
    setup = _fenced_commands(readme, "Python ≥")[0]
    for pinned in re.findall(r"torch==[\d.]+|\"\.\[[^\]]+\]\"", setup):
        assert pinned in ci, f"the README's setup installs {pinned}; .ci/run does not"
    assert _fenced_commands(readme, "The main job") == ["toolkit compare"]


def test_readme_is_short_and_names_every_plant_and_controller():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= README_MAX_LINES
    for name in plants.names() + controllers.names():
        assert f"`{name}`" in readme, f"the README does not name {name!r}"


def _slug(heading: str) -> str:
    """GitHub's anchor for a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)
    return {_slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", text, re.M)}


@pytest.mark.parametrize("doc", DOCS)
def test_relative_links_resolve(doc):
    path = ROOT / doc
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target):
            continue                                   # http:, https:, mailto:
        file, _, anchor = target.partition("#")
        linked = (path.parent / file).resolve() if file else path
        assert linked.exists(), f"{doc}: link to {target!r}: no such file"
        if anchor:
            assert anchor in _anchors(linked), f"{doc}: link to {target!r}: no such heading"


def test_no_reference_to_facts_md():
    hits = []
    for pattern in ("**/*.py", "**/*.md", "**/*.ipynb"):
        for path in ROOT.glob(pattern):
            if path == Path(__file__).resolve() or any(
                    part.startswith(".") or part in ("build", "results")
                    for part in path.relative_to(ROOT).parts):
                continue
            if "FACTS" + ".md" in path.read_text(encoding="utf-8", errors="replace"):
                hits.append(str(path.relative_to(ROOT)))
    assert not hits, f"these files cite FACTS.md, which is not in the repository: {hits}"

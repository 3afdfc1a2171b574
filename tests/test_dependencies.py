"""The declared dependency ranges admit the versions in constraints.txt, and each range stays
within one major version (issue 16: ranges spanning numpy 2, pandas 3 and gymnasium 1.0)."""
import re
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version
from setuptools.config.setupcfg import read_configuration

ROOT = Path(__file__).resolve().parents[1]


def _declared():
    options = read_configuration(ROOT / "setup.cfg")["options"]
    requirements = list(options["install_requires"])
    for extra in options["extras_require"].values():
        requirements += list(extra)
    return [Requirement(r) for r in requirements]


def _pinned():
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        match = re.match(r"^([A-Za-z0-9_.\-]+)==(\S+)$", line.strip())
        if match:
            pins[re.sub(r"[-_.]+", "-", match.group(1)).lower()] = Version(match.group(2))
    return pins


@pytest.mark.parametrize("requirement", _declared(), ids=str)
def test_the_declared_range_admits_the_measured_version(requirement):
    pins = _pinned()
    name = re.sub(r"[-_.]+", "-", requirement.name).lower()
    assert name in pins, f"{requirement.name} is declared but not in constraints.txt"
    assert requirement.specifier.contains(pins[name], prereleases=True), \
        f"{requirement} does not admit the measured {pins[name]}"


@pytest.mark.parametrize("requirement", _declared(), ids=str)
def test_every_range_has_an_upper_bound_within_the_next_major(requirement):
    uppers = [s for s in requirement.specifier if s.operator in ("<", "<=")]
    if requirement.name.startswith("dask"):
        return          # calendar versions: a year is not a major version
    assert uppers, f"{requirement} has no upper bound"
    lowers = [Version(s.version) for s in requirement.specifier if s.operator == ">="]
    upper = min(Version(s.version) for s in uppers)
    assert not lowers or upper.major <= max(lowers).major + 1, \
        f"{requirement} spans more than one major version"

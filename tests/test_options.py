"""Every option of every registered plant and controller is documented and an unknown one is
refused (issue 14, item 4's meta-test, in python-control's spirit)."""
import inspect
import re

import pytest

import controllers
import plants


def _documented_parameters(cls) -> set:
    """Names on numpydoc parameter lines (``name : type`` or ``a, b : type``) of the class's
    docstrings and its bases' in this project."""
    names = set()
    for klass in cls.__mro__:
        if klass.__module__.split(".")[0] not in ("controllers", "plants"):
            continue
        for doc in (klass.__doc__, klass.__dict__.get("__init__", None).__doc__
                    if "__init__" in klass.__dict__ else None):
            for line in inspect.cleandoc(doc or "").splitlines():
                match = re.match(r"^\s*([A-Za-z_][\w, ]*?)\s*:(\s|$)", line)
                if match:
                    names.update(n.strip() for n in match.group(1).split(","))
    return names


def _options(kind, name):
    if kind == "controller":
        return list(controllers.controller_class(name).OPTIONS)
    return list(plants.plant_class(name)._OPTIONS)


CASES = [("controller", n) for n in controllers.names()] + [("plant", n) for n in plants.names()]


@pytest.mark.parametrize("kind, name", CASES)
def test_every_option_is_documented(kind, name):
    cls = (controllers.controller_class if kind == "controller" else plants.plant_class)(name)
    options = _options(kind, name)
    assert options, f"{name} declares no options"
    undocumented = sorted(set(options) - _documented_parameters(cls))
    assert not undocumented, f"{kind} {name!r}: options without a docstring entry: {undocumented}"


@pytest.mark.parametrize("kind, name", CASES)
def test_an_unknown_option_is_refused_by_name(kind, name):
    make = controllers.make if kind == "controller" else plants.make
    with pytest.raises(TypeError, match="no_such_option"):
        make(name, no_such_option=1)


@pytest.mark.parametrize("name", controllers.names())
def test_a_controllers_signature_shows_its_options(name):
    cls = controllers.controller_class(name)
    parameters = inspect.signature(cls).parameters
    assert list(parameters) == [*cls.OPTIONS, "name"]
    assert all(parameters[k].default is v or parameters[k].default == v
               for k, v in cls.OPTIONS.items())


@pytest.mark.parametrize("value", [True, "3", None, float("nan"), float("inf"), 2.5, 0, -1])
def test_a_count_must_be_a_positive_integer(value):
    from plants import checks
    with pytest.raises(ValueError, match="horizon must be a positive integer"):
        checks.count(value, "horizon")


def test_counts_and_numbers_come_back_in_plain_types():
    import numpy as np

    from plants import checks
    assert checks.count(7.0, "days") == 7 and type(checks.count(np.int64(3), "n")) is int
    assert checks.count(0, "epochs", minimum=0) == 0
    assert checks.number(np.float32(0.5), "kappa") == 0.5
    for bad in (True, "1", float("nan"), -0.1):
        with pytest.raises(ValueError, match="kappa must be a non-negative number"):
            checks.number(bad, "kappa")
    with pytest.raises(ValueError, match="tol must be a positive number"):
        checks.number(0.0, "tol", strict=True)

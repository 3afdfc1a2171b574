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
    return list(plants.plant_options(name))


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
    assert list(parameters) == list(cls.OPTIONS) and list(parameters)[-1] == "name"
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in parameters.values())
    assert all(parameters[k].default is v or parameters[k].default == v
               for k, v in cls.OPTIONS.items())
    # the class attributes are the declaration IDEs read (dataclass_transform)
    assert all(getattr(cls, k) is v or getattr(cls, k) == v for k, v in cls.OPTIONS.items())
    assert hasattr(controllers.base.BaseController, "__dataclass_transform__")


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


# ------------------------------------------------------------- the declaration itself
def _declared(**extra):
    from plants import checks

    from controllers.base import BaseController
    from controllers.options import option

    class Toy(BaseController):
        """Parameters
        ----------
        horizon : int
        tol : float
        verbose : bool
        """

        name = "toy"
        horizon: int = option(24, checks.count)
        tol: float = option(1e-6, checks.number, strict=True)
        verbose: bool = False
        target: float | None = None

        def act(self, obs, info):
            return obs

    return Toy


def test_a_declared_check_runs_at_construction_and_stores_its_result():
    Toy = _declared()
    assert Toy(horizon=7.0).horizon == 7 and type(Toy(horizon=7.0).horizon) is int
    with pytest.raises(ValueError, match="controller 'toy': horizon must be a positive integer"):
        Toy(horizon=0)
    with pytest.raises(ValueError, match="controller 'mine': tol must be a positive number"):
        Toy(tol=0.0, name="mine")
    with pytest.raises(ValueError, match="verbose must be True or False"):
        Toy(verbose="no")
    assert Toy(target=None).target is None                  # None: the default behaviour
    with pytest.raises(TypeError, match="unknown.*horizn"):
        Toy(horizn=3)


def test_a_subclass_changes_a_default_by_assignment_and_drops_an_option_as_classvar():
    from typing import ClassVar
    Toy = _declared()

    class Fixed(Toy):
        name = "fixed"
        horizon = 12
        tol: ClassVar[float] = 1e-3

    assert Fixed.OPTIONS["horizon"] == 12 and Fixed().horizon == 12
    assert "tol" not in inspect.signature(Fixed).parameters and Fixed().tol == 1e-3
    with pytest.raises(TypeError, match="tol"):
        Fixed(tol=1.0)
    assert Toy.OPTIONS["horizon"] == 24 and "tol" in Toy.OPTIONS     # the base is untouched


def test_an_options_mapping_is_refused_with_the_way_to_declare():
    from controllers.base import BaseController
    with pytest.raises(TypeError, match="annotated class attributes"):
        class Old(BaseController):
            OPTIONS = {"horizon": 24}


def test_lqr_kalman_fixes_its_estimator():
    assert "estimator" not in controllers.controller_class("lqr+kalman").OPTIONS
    assert controllers.make("lqr+kalman").estimator == "kalman"
    with pytest.raises(TypeError, match="estimator"):
        controllers.make("lqr+kalman", estimator="observer")


@pytest.mark.parametrize("name", plants.names())
def test_a_plants_signature_is_its_declaration(name):
    """Plants declare their options as keyword-only arguments: the signature is the list."""
    parameters = inspect.signature(plants.plant_class(name)).parameters.values()
    assert parameters and all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in parameters)
    assert list(plants.plant_options(name)) == [p.name for p in parameters]
    with pytest.raises(TypeError, match=r"valid.*days"):
        plants.make(name, dayz=3)

"""Declared options: a controller or estimator states each option once, as an annotated class
attribute, and everything else reads that one declaration.

::

    class MyController(BaseController):
        name = "mine"
        horizon: int = option(24, checks.count)      # checked: a positive integer
        target: float | None = None                  # None: the plant's comfort target
        warm_start: bool = True                      # a bool default is checked as a switch

The declaration gives the class

- its keyword-only signature (``inspect.signature``, ``help()``, notebooks' completion), and
  static completion in IDEs through :func:`typing.dataclass_transform`;
- :attr:`OPTIONS`, the ``{name: default}`` mapping that the CLI, the sweep's grid and
  checkpoints read;
- validation at construction: an unknown keyword is a ``TypeError`` naming it and the valid
  ones; each option's check (from :mod:`plants.checks`) runs on the given value, and its
  result is what the attribute holds; None given for an option whose default is None (or
  declared ``optional``) is not checked (None means "the default behaviour").

A subclass inherits its base's options; it changes a default by assigning the attribute
without an annotation, and removes an option by redeclaring it as a ``ClassVar`` (a fixed
value of the class). Checks that tie several options together go in ``__post_init__``, which
runs after every option is set, as in :mod:`dataclasses`.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, dataclass_transform

from plants import checks

__all__ = ["option", "Option", "Configurable"]


@dataclass(frozen=True)
class Option:
    """One declared option: its default and the check its value goes through.

    Attributes
    ----------
    default :
        The value when the keyword is not given.
    check : callable, optional
        ``check(value, what) -> value``, e.g. :func:`plants.checks.count`; ``what`` names the
        option in the message.
    optional : bool
        None skips the check (None meaning "the default behaviour").
    """

    default: Any = None
    check: Callable[[Any, str], Any] | None = None
    optional: bool = True


def option(default: Any = None, check: Callable | None = None, *, optional: bool = False,
           **bounds) -> Any:
    """Declare an option with a check, e.g. ``epochs: int = option(30, checks.count)``.

    Parameters
    ----------
    default :
        The value when the keyword is not given.
    check : callable, optional
        ``check(value, what, **bounds)`` returning the value to store (a function of
        :mod:`plants.checks`, or one's own raising ``ValueError``).
    optional : bool
        None is a valid value that skips the check (always so when ``default`` is None).
    **bounds
        Keywords of ``check``, e.g. ``minimum=0`` for :func:`plants.checks.count`.
    """
    if bounds and check is None:
        raise TypeError(f"option(): bounds {sorted(bounds)} need a check")
    if bounds:
        base = check

        def check(value, what):
            return base(value, what, **bounds)
    return Option(default, check, optional or default is None)


def _is_classvar(annotation) -> bool:
    text = annotation if isinstance(annotation, str) else repr(annotation)
    return text.startswith(("ClassVar", "typing.ClassVar")) or annotation is ClassVar


@dataclass_transform(kw_only_default=True, field_specifiers=(option,))
class Configurable:
    """Base of classes whose keyword options are declared as annotated class attributes.

    Subclasses name themselves in messages through :meth:`_owner`.
    """

    #: ``{option: default}`` in declaration order (inherited options first), set per class.
    OPTIONS: ClassVar[dict] = {}
    _CHECKS: ClassVar[dict] = {}
    #: Options kept at the end of the signature (a base's ``name``, after the class's own).
    _TRAILING: ClassVar[tuple] = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "OPTIONS" in cls.__dict__:
            raise TypeError(f"{cls.__name__}: declare options as annotated class attributes "
                            "(e.g. 'horizon: int = 24'), not as an OPTIONS mapping")
        defaults, option_checks = dict(cls.OPTIONS), dict(cls._CHECKS)
        own = cls.__dict__.get("__annotations__", {})
        for key, annotation in own.items():
            if _is_classvar(annotation):
                defaults.pop(key, None)
                option_checks.pop(key, None)
                continue
            if key not in cls.__dict__:
                raise TypeError(f"{cls.__name__}: option {key!r} needs a default")
            declared = cls.__dict__[key]
            if not isinstance(declared, Option):
                declared = Option(declared, optional=declared is None)
            check = declared.check
            if check is None and isinstance(declared.default, bool):
                # A switch is a switch: "no" or 0 must not silently mean True or False.
                check = checks.switch
            setattr(cls, key, declared.default)
            defaults[key] = declared.default
            option_checks[key] = (check, declared.optional)
        # An inherited option given a new default by plain assignment.
        for key in defaults:
            if key not in own and key in cls.__dict__:
                defaults[key] = cls.__dict__[key]
        for key in cls._TRAILING:
            if key in defaults:
                defaults[key] = defaults.pop(key)
        cls.OPTIONS, cls._CHECKS = defaults, option_checks
        cls.__signature__ = inspect.Signature(
            [inspect.Parameter(key, inspect.Parameter.KEYWORD_ONLY, default=default)
             for key, default in defaults.items()])

    def __init__(self, **options):
        owner = self._owner(options)
        checks.reject_unknown_options(owner, options, self.OPTIONS)
        for key, default in self.OPTIONS.items():
            value = options.get(key, default)
            check, optional = self._CHECKS[key]
            if check is not None and not (value is None and optional):
                value = check(value, f"{owner}: {key}")
            setattr(self, key, value)
        #: The options given, as given (``repr`` and copies show them).
        self.options = dict(options)
        self.__post_init__()

    def _owner(self, options: dict) -> str:
        """How messages name this object, e.g. ``"controller 'pid'"``."""
        return type(self).__name__

    def __post_init__(self) -> None:
        """Checks across options and derived attributes; runs once every option is set."""

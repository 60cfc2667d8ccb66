"""The registry of QP solver types (PermonQP's QPSRegister): each type has its own option
table and its own pieces of the lifecycle; :class:`orthofric.qp.solver.QPSolver` runs the
lifecycle and holds the options common to all types.

A type registers itself with :func:`register` under its ``name``; ``-<prefix>qps_type``
chooses one of :data:`TYPES`. A type object is a :class:`QPType`: it reads its own options
(``set_from_options``), checks them (``validate``), and supplies ``set_up``, ``solve`` and
``view`` for the solver that owns it.
"""

from __future__ import annotations

from petsc4py import PETSc

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar


@dataclass(frozen=True)
class Option:
    """One solver option: ``-<prefix><name>``, stored as attribute ``attr`` of its owner (the
    :class:`QPSolver` for the common options, the type object for a type's).

    Attributes:
        name: option name without the prefix (``qps_rtol``).
        attr: attribute of the owner that holds the value.
        kind: str, float, int or bool.
        default: default value.
        help: one line: what it means.
        expected: what a valid value is (for the error message); None if any value is.
        valid: predicate on the value, or None.
        choices: the allowed values of a string option, or None.
    """

    name: str
    attr: str
    kind: type
    default: object
    help: str
    expected: str | None = None
    valid: Callable[[object], bool] | None = None
    choices: tuple[str, ...] | None = None

    def check(self, value: object) -> None:
        """Refuse ``value`` with a ValueError naming the option and what was expected."""
        if self.choices is not None and value not in self.choices:
            raise ValueError(f"{self.name}: expected one of {self.choices}, got {value!r}")
        if self.valid is not None and not self.valid(value):
            raise ValueError(f"{self.name}: expected {self.expected}, got {value!r}")

    def help_line(self, prefix: str, width: int) -> str:
        """``  -<prefix><name>  help (default ...)`` for :func:`options_help`."""
        d = self.default
        default = str(d).lower() if self.kind is bool else f"{d:g}" if self.kind in (
            float, int) else d
        return f"  -{prefix + self.name:<{width}} {self.help} (default {default})"


def set_defaults(owner: object, table: tuple[Option, ...]) -> None:
    """Give ``owner`` the default of every option of ``table``."""
    for opt in table:
        setattr(owner, opt.attr, opt.default)


def read_options(owner: object, table: tuple[Option, ...], opts: PETSc.Options) -> None:
    """Read every option of ``table`` from ``opts`` (a prefixed options database) into
    ``owner``; an option not given keeps the owner's current value."""
    getters = {str: opts.getString, float: opts.getReal, int: opts.getInt, bool: opts.getBool}
    for opt in table:
        setattr(owner, opt.attr, getters[opt.kind](opt.name, getattr(owner, opt.attr)))


def validate_options(owner: object, table: tuple[Option, ...]) -> None:
    """Check the value of every option of ``table`` held by ``owner`` (ValueError)."""
    for opt in table:
        opt.check(getattr(owner, opt.attr))


class QPType:
    """A solver type: its option table :attr:`OPTIONS` (read under the solver's prefix) and
    its pieces of the lifecycle. The type object holds the values of its options.

    Class attributes:
        name: the value of ``-qps_type`` (or of SMALSE-M's inner type) that chooses it.
        OPTIONS: the type's own options.
        equality: whether it solves problems with G x = e (and only those).

    Besides these, a type supplies ``alpha_factor`` (its step α ||A||), ``set_up(qps)``,
    ``solve(qps, x0, mu0, restart) -> (reason, history)`` and ``solution(qps) -> (x,
    ||r^red||, ||Gx - e||, ν)``, ``qps`` being the owning QPSolver; a type with G x = e also
    ``step(qps)`` and ``initialise(qps, x0, mu0)``.
    """

    name: ClassVar[str]
    OPTIONS: ClassVar[tuple[Option, ...]] = ()
    equality: ClassVar[bool] = False

    def __init__(self) -> None:
        set_defaults(self, self.OPTIONS)

    def set_from_options(self, opts: PETSc.Options) -> None:
        """Read the type's options from the prefixed options database."""
        read_options(self, self.OPTIONS, opts)

    def option_names(self) -> set[str]:
        """The options this type (and any type it owns) reads."""
        return {o.name for o in self.OPTIONS}

    def validate(self) -> None:
        """Check the type's option values (ValueError naming the option)."""
        validate_options(self, self.OPTIONS)

    def describe(self) -> str:
        """The type as the error messages and the monitor name it (``smalsem (inner spg)``)."""
        return self.name

    def norm_factor(self) -> float:
        """||iteration matrix|| / ||A|| as the type's α assumes it (1 without G x = e)."""
        return 1.0

    def set_radius_changed(self) -> None:
        """Note that the radii of Λ changed (only a type with a kept state cares)."""

    def view(self) -> str:
        """The type's configuration, one clause for :meth:`QPSolver.view`."""
        return ", ".join(f"{o.name.removeprefix('qps_')} {getattr(self, o.attr)}"
                         for o in self.OPTIONS)


TYPES: dict[str, type[QPType]] = {}
"""The registered solver types by name (filled by :func:`register` when their modules are
imported; :mod:`orthofric.qp.solver` imports them all)."""


def register(cls: type[QPType]) -> type[QPType]:
    """Class decorator: add the type ``cls`` to :data:`TYPES` under ``cls.name``."""
    if cls.name in TYPES or cls.name == "auto":
        raise ValueError(f"qps_type: the name {cls.name!r} is already taken")
    TYPES[cls.name] = cls
    return cls


def owner_of(name: str) -> str | None:
    """The registered type whose table has the option ``name``, or None."""
    return next((t for t, cls in TYPES.items() if name in {o.name for o in cls.OPTIONS}), None)

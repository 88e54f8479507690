"""One registry type for every extensible part: planners, physics models, sensors, solvers.

A :class:`Registry` maps a name to a target: the object itself, or ``"module:attribute"``
imported the first time it is used (so listing the choices imports nothing heavy). An entry
may name the optional modules it needs and the extra that installs them: it is then listed
as unavailable, with the install hint, while they are missing (:meth:`Registry.available`).
Adding one is one file with the class and one ``register`` call; the CLI, the executor and
the campaigns read the registry, never a list of their own.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Generic, TypeVar, cast

from mobipulator.errors import InvalidValueError, MissingDependencyError

T = TypeVar("T")


@dataclass(frozen=True)
class Entry:
    """One registered choice.

    Attributes:
        name: what users type (``--planner search``).
        target: the object, or ``"module:attribute"`` imported on first use.
        description: one line for listings.
        requires: top-level modules it needs beyond the base install.
        extra: the ``pip install 'mobipulator[extra]'`` that brings them.
    """

    name: str
    target: Any
    description: str = ""
    requires: tuple[str, ...] = ()
    extra: str | None = None

    def missing(self) -> tuple[str, ...]:
        """The required modules that cannot be imported here."""
        return tuple(m for m in self.requires if importlib.util.find_spec(m) is None)

    def install_hint(self) -> str:
        extra = self.extra or "all"
        return f"pip install 'mobipulator[{extra}]'"


class Registry(Generic[T]):
    """Named choices of one kind (``kind`` names it in messages: "planner", "sensor")."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Entry] = {}
        self._loaded: dict[str, T] = {}

    def register(
        self,
        name: str,
        target: T | str,
        description: str = "",
        *,
        requires: tuple[str, ...] = (),
        extra: str | None = None,
        replace: bool = False,
    ) -> None:
        """Add ``name``; a second registration of a name raises unless ``replace``."""
        if not isinstance(name, str) or not name or name != name.strip():
            raise InvalidValueError(f"{self.kind} name", name, "a non-empty name without spaces")
        if name in self._entries and not replace:
            raise InvalidValueError(
                f"{self.kind} name", name, f"a name not registered yet (have {self.names()})"
            )
        if isinstance(target, str) and target.count(":") != 1:
            raise InvalidValueError(f"{self.kind} {name} target", target, "'module:attribute'")
        self._entries[name] = Entry(name, target, description, tuple(requires), extra)
        self._loaded.pop(name, None)

    def unregister(self, name: str) -> None:
        """Remove ``name`` (tests that register a trivial one clean up with this)."""
        self._entries.pop(name, None)
        self._loaded.pop(name, None)

    def names(self) -> list[str]:
        """The registered names, sorted."""
        return sorted(self._entries)

    def entry(self, name: str) -> Entry:
        """The entry of ``name``; InvalidValueError naming the choices for an unknown one."""
        if not isinstance(name, str) or name not in self._entries:
            raise InvalidValueError(self.kind, name, f"one of {self.names()}")
        return self._entries[name]

    def available(self, name: str) -> bool:
        """True when every module ``name`` needs can be imported."""
        return not self.entry(name).missing()

    def describe(self) -> list[tuple[str, str, str]]:
        """(name, description, "available" or "unavailable: <install hint>") for listings."""
        out = []
        for name in self.names():
            e = self._entries[name]
            gone = e.missing()
            state = "available" if not gone else f"unavailable: {e.install_hint()}"
            out.append((name, e.description, state))
        return out

    def summary(self) -> str:
        """``"name: description; ..."`` of every member (the help of a flag that picks one)."""
        return "; ".join(f"{name}: {text}" for name, text, _ in self.describe())

    def load(self, name: str) -> T:
        """The object registered as ``name`` (imported on first use).

        Raises InvalidValueError for an unknown name and MissingDependencyError with the
        install hint when a module it needs is missing."""
        e = self.entry(name)
        if name in self._loaded:
            return self._loaded[name]
        gone = e.missing()
        if gone:
            raise MissingDependencyError(
                f"{self.kind} {name!r} needs {', '.join(gone)}: {e.install_hint()}"
            )
        if isinstance(e.target, str):
            module, attr = e.target.split(":")
            obj = cast(T, getattr(importlib.import_module(module), attr))
        else:
            obj = cast(T, e.target)
        self._loaded[name] = obj
        return obj

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self._entries)


__all__ = ["Entry", "Registry"]

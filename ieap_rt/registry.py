"""A registry of kinds chosen by name in a config (controller, estimator and reference kinds).

Each entry names where the kind's object lives (``"module:attribute"``, imported on first use, so
a command imports only the kinds its config names); tests and plugins may :meth:`Registry.register`
an object at run time. An unknown name is a :class:`~ieap_rt.errors.ConfigError` in the family's
own words, never a silent fallback.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module
from typing import Generic, Protocol, TypeVar

from .errors import ConfigError, DesignError

__all__ = ["Registry"]



class _Named(Protocol):
    @property
    def name(self) -> str: ...


K = TypeVar("K", bound=_Named)


class Registry(Generic[K]):
    """Kinds of one family by name: ``entries`` name -> ``"module:attribute"`` of an instance of
    ``cls`` whose ``name`` is that name; ``unknown(name, known)`` is the one-line error of a name
    not registered."""

    def __init__(self, family: str, cls: type[K], entries: dict[str, str],
                 unknown: Callable[[str, list[str]], str]) -> None:
        self.family = family
        self.cls = cls
        self.entries = entries
        self.unknown = unknown
        self.loaded: dict[str, K] = {}

    def names(self) -> list[str]:
        """The registered names in registration order (no module is imported)."""
        return list(dict.fromkeys([*self.entries, *self.loaded]))

    def register(self, kind: K, *, replace: bool = False) -> None:
        """Register a kind at run time (tests, plugins); a name in use is refused unless ``replace``."""
        name = kind.name
        if not replace and name in self.names():
            raise DesignError(f"{self.family} kind {name!r} is already registered")
        self.loaded[name] = kind

    def unregister(self, name: str) -> None:
        """Forget a kind registered at run time (a test's teardown)."""
        self.loaded.pop(name, None)

    def get(self, name: str) -> K:
        """The kind registered as ``name`` (its module imported on first use)."""
        if name in self.loaded:
            return self.loaded[name]
        where = self.entries.get(name)
        if where is None:
            raise ConfigError(self.unknown(name, self.names()))
        module, attr = where.split(":")
        kind = getattr(import_module(module), attr)
        if not isinstance(kind, self.cls) or kind.name != name:
            raise DesignError(f"{self.family} kind {name!r}: {where} is not its {self.cls.__name__}")
        self.loaded[name] = kind
        return kind

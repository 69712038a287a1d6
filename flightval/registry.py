"""One registry pattern for what flightval can be extended with: logics, formulations, encoders.

A :class:`Registry` holds named items in the order they were registered.
Everything that offers a choice among them (the command line, a scenario's
checks, the transcription) asks the registry when it needs the names, so an
item registered later is a choice like the shipped ones.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Generic, TypeVar

from flightval.errors import FlightvalError

Item = TypeVar("Item")


class Registry(Generic[Item]):
    """Items of one ``kind`` (a word for messages, e.g. ``"encoding"``) by their ``name`` attribute.

    Iterating it, or testing ``in``, gives the names as they are now: a
    registry can stand wherever a live tuple of names is wanted (argparse's
    ``choices``).
    """

    def __init__(self, kind: str, items=()):
        self.kind = kind
        self._items: dict[str, Item] = {}
        for item in items:
            self.register(item)

    def register(self, item: Item) -> Item:
        """Make ``item`` available by its name; returns it. Raises FlightvalError for a name another item has."""
        name = item.name
        if name in self._items and self._items[name] is not item:
            raise FlightvalError(f"a {self.kind} named '{name}' is already registered")
        self._items[name] = item
        return item

    def unregister(self, name: str) -> None:
        """Forget the item called ``name``. Raises FlightvalError for a name not registered."""
        self.find(name)
        del self._items[name]

    def find(self, name: str) -> Item:
        """The item called ``name``. Raises FlightvalError for an unknown name, listing the known ones."""
        if name not in self._items:
            raise FlightvalError(f"unknown {self.kind} '{name}' (known: {', '.join(self._items)})")
        return self._items[name]

    def names(self) -> tuple[str, ...]:
        """Every registered name, in the order registered."""
        return tuple(self._items)

    def items(self) -> tuple[Item, ...]:
        """Every registered item, in the order registered."""
        return tuple(self._items.values())

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __len__(self) -> int:
        return len(self._items)

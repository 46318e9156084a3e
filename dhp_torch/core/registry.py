"""The extension point: a family of interchangeable parts, registered by name.

The core looks a part up by the name a config key gives (``algo.costate=lookahead``) and registers its
own members, the paper's forms, where it defines them; the research variants register theirs from
:mod:`dhp_torch.variants`, which the apps and the API import before they read a config. A name that no
member registered is a user's mistake: one line naming the key and the allowed names (exit 2 in the
apps), before any long work.

A member of your own registers the same way, from your code, before the run is built::

    from dhp_torch.algorithms.dhp import COSTATES, CurrentCostate

    @COSTATES.register("mine")
    class MyCostate(CurrentCostate):
        def target(self, algorithm, critic, model, action, batch):
            return 0.5 * super().target(algorithm, critic, model, action, batch)

and is then chosen as any other: ``DHP(plant, delay, costate="mine")`` or ``algo.costate=mine``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Generic, TypeVar

from dhp_torch.core.errors import ConfigError

VARIANTS = "dhp_torch.variants"
"""The package whose import registers the research members (looked up in ``sys.modules``, never
imported here)."""

T = TypeVar("T")

NO_COLUMNS = (0, None, "", "0", "None")
"""Values of ``algo.phase`` (as a run sets or records it) that choose the paper's window entry."""


def columns_name(phase) -> str:
    """The member that ``algo.phase`` names in the families of what a window entry carries beside the
    state (:data:`~dhp_torch.dynamics.state.COLUMNS`, :data:`~dhp_torch.core.labels.COLUMN_LABELS`):
    ``none`` for 0 (or unset: :data:`NO_COLUMNS`), ``clock`` for h ≥ 1 harmonics."""
    return "none" if phase in NO_COLUMNS else "clock"


class Family(Generic[T]):
    """Named members of one kind of part, chosen by the config key ``key``.

    Parameters
    ----------
    key
        The dotted config key whose value names a member (``algo.costate``): the key of the one-line
        error of an unknown name.
    """

    def __init__(self, key: str) -> None:
        self.key = key
        self._members: dict[str, T] = {}

    def register(self, name: str) -> Callable[[T], T]:
        """A decorator that registers its class (or function) as the member ``name``.

        Raises
        ------
        ValueError
            If ``name`` is taken already: two members of one name would make a config ambiguous.
        """

        def add(member: T) -> T:
            if name in self._members:
                raise ValueError(f"{self.key}: a member named {name!r} is registered already")
            self._members[name] = member
            return member

        return add

    def get(self, name: str) -> T:
        """The member ``name``.

        Raises
        ------
        ConfigError
            On :attr:`key`, naming the allowed members, if none is registered under ``name``.
        """
        if not isinstance(name, str) or name not in self._members:
            hint = f" (the research members register when {VARIANTS} is imported)"
            hint = "" if VARIANTS in sys.modules else hint
            raise ConfigError(self.key, f"unknown option {name!r}; allowed: {', '.join(self._members)}{hint}")
        return self._members[name]

    def unregister(self, name: str) -> None:
        """Forget the member ``name`` (a test's or a session's own member, once it is done)."""
        del self._members[name]

    def names(self) -> tuple[str, ...]:
        """The registered names, in the order they were registered."""
        return tuple(self._members)

    def __contains__(self, name: object) -> bool:
        return name in self._members

"""The one way an entry joins a contact-model registry (normal, tangential, rolling)."""
from __future__ import annotations


def add_entry(registry: dict, aspect: str, name: str, entry, replace: bool):
    """Put ``entry`` in ``registry`` under ``name``; an existing name is refused unless ``replace``.
    ``aspect`` names the registry in the message ("normal", "tangential", "rolling"). Returns the entry."""
    if name in registry and not replace:
        raise ValueError(f"{aspect} model {name!r} is already registered (pass replace=True to change it)")
    registry[name] = entry
    return entry

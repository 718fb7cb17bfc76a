"""A user's class named ``package.module:Class`` in a scenario: the one importer the
registries share (the control laws, the attacks, the strategies), here because it is the
lowest layer."""

from __future__ import annotations

import importlib


def import_class(spec: str, base: type, known, public: str) -> type:
    """The subclass of ``base`` that ``spec`` (``module:Class``) names; ValueError with what
    was expected otherwise (``known``: the registered names, ``public``: where users import
    ``base`` from, for the message)."""
    if ":" not in spec:
        raise ValueError(f"one of {', '.join(known)}, or module:Class")
    module, _, attr = spec.partition(":")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"an importable module:Class ({type(exc).__name__}: {exc})") from None
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise ValueError(f"a subclass of {public} ({spec} is {cls!r})")
    return cls

"""Strict JSON: the one reader of the JSON documents ripcli takes in (scenes, models, manifests, log metadata).

Boundary helper, standard library only. Python's ``json`` is lenient where a hand-edited file goes wrong
silently: a key given twice keeps the last value, and ``NaN``/``Infinity`` are read as numbers. Here a
duplicate key and a non-finite constant are each refused through an error the caller builds (its own
error class and wording), and text decodes as UTF-8 with a leading BOM dropped (Windows editors write one).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

Refusal = Callable[[str], BaseException]  # the key or constant name -> the exception to raise


def decode_text(data: bytes) -> str:
    """``data`` as UTF-8 text, a BOM before it dropped (UnicodeDecodeError if it is not UTF-8)."""
    return data.decode("utf-8-sig")


def duplicate_key(key: str) -> ValueError:
    """The refusal of a key given twice in a scene or model file (a mistake, not last-wins)."""
    shown = repr(key)
    shown = shown if len(shown) <= 40 else shown[:37] + "..."
    return ValueError(f"key {shown} appears twice in one object (give each once)")


def unique_keys(duplicate: Refusal) -> Callable[[list[tuple[str, Any]]], dict[str, Any]]:
    """json's ``object_pairs_hook`` that raises ``duplicate(key)`` for the first key an object gives twice."""
    def build(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        seen: set[str] = set()
        for key, _ in pairs:
            if key in seen:
                raise duplicate(key)
            seen.add(key)
        return dict(pairs)
    return build


def no_constants(constant: Refusal) -> Callable[[str], Any]:
    """json's ``parse_constant`` that raises ``constant(name)`` for NaN, Infinity and -Infinity."""
    def refuse(name: str) -> Any:
        raise constant(name)
    return refuse


def loads(text: str | bytes, *, duplicate: Refusal | None = None, constant: Refusal | None = None) -> Any:
    """``json.loads`` refusing duplicate keys with ``duplicate`` and non-finite constants with ``constant``
    (either None: allowed, as json does). json's own errors (JSONDecodeError, RecursionError) pass through."""
    hooks: dict[str, Any] = {}
    if duplicate is not None:
        hooks["object_pairs_hook"] = unique_keys(duplicate)
    if constant is not None:
        hooks["parse_constant"] = no_constants(constant)
    return json.loads(text, **hooks)

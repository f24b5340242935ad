"""The one check of a scenario name and its variant, for every family of synthesised demonstrations."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ripcli.errors import InputError


def check_variant(known: Mapping[str, Sequence[str]], scenario: str, variant: str) -> None:
    """InputError naming the known scenarios (or the scenario's known variants) unless both are in ``known``."""
    if scenario not in known:
        raise InputError(f"scenario {scenario!r} is unknown; known: {', '.join(known)}.")
    if variant not in known[scenario]:
        raise InputError(f"variant {variant!r} is unknown for {scenario}; known: {', '.join(known[scenario])}.")

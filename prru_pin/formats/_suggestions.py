"""The names a misspelt one likely meant, for messages (difflib's ratio, closest first)."""

from __future__ import annotations

import difflib
from collections.abc import Sequence


def close_matches(name: str, names: Sequence[str]) -> list[str]:
    """The (at most 3) ``names`` closest to ``name``, closest first (ties in ``names`` order):
    a typo's likely meaning."""
    score = {n: difflib.SequenceMatcher(None, name, n).ratio() for n in names}
    close = [n for n in names if score[n] >= 0.6]  # difflib.get_close_matches's cutoff
    return sorted(close, key=lambda n: -score[n])[:3]  # a stable sort keeps the ties' order


def closest_first(name: str, names: Sequence[str]) -> list[str]:
    """``names`` with :func:`close_matches` first (shown even when a long list of valid names
    is cut short), the others in their order."""
    close = close_matches(name, names)
    return [*close, *(n for n in names if n not in close)]


__all__ = ["close_matches", "closest_first"]

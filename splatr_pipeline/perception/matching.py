"""Matching current-side nodes (where objects are now) with goal-side nodes (where they should be):
Hungarian (scipy ``linear_sum_assignment``) or greedy, over a similarity matrix, accepted above a
threshold and ordered by similarity. Pure functions on arrays.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def hungarian(similarity: np.ndarray, min_similarity: float) -> list[tuple[int, int, float]]:
    """Maximum-similarity one-to-one assignment among pairs above ``min_similarity``.

    Returns (row, col, similarity) sorted by similarity, highest first.
    """
    from scipy.optimize import linear_sum_assignment

    if similarity.size == 0:
        return []
    # pairs at or below the threshold may not be chosen, so they cannot displace acceptable ones
    gated = np.where(similarity > min_similarity, similarity, -1e6)
    rows, cols = linear_sum_assignment(-gated)
    pairs = [(int(r), int(c), float(similarity[r, c])) for r, c in zip(rows, cols)]
    return sorted([p for p in pairs if p[2] > min_similarity], key=lambda p: -p[2])


def greedy(similarity: np.ndarray, min_similarity: float) -> list[tuple[int, int, float]]:
    """Repeatedly take the most similar free pair above the threshold."""
    out: list[tuple[int, int, float]] = []
    if similarity.size == 0:
        return out
    order = np.argsort(-similarity, axis=None, kind="stable")
    used_r: set[int] = set()
    used_c: set[int] = set()
    for flat in order:
        r, c = np.unravel_index(int(flat), similarity.shape)
        s = float(similarity[r, c])
        if s <= min_similarity:
            break
        if r in used_r or c in used_c:
            continue
        used_r.add(int(r))
        used_c.add(int(c))
        out.append((int(r), int(c), s))
    return out


MATCHERS: dict[str, Callable[[np.ndarray, float], list[tuple[int, int, float]]]] = {
    "hungarian": hungarian,
    "greedy": greedy,
}


def match_kind(
    displacement_m: float,
    gap_m: float,
    *,
    open_max_displacement_m: float,
    open_max_gap_m: float,
) -> str:
    """ "open" when the pair sits in place (an openness change: a drawer or door front and the
    place it left touch each other), else "move". In place: the clouds come within
    ``open_max_gap_m`` of each other and the centroids within ``open_max_displacement_m``."""
    if gap_m < open_max_gap_m and displacement_m < open_max_displacement_m:
        return "open"
    return "move"

"""Choosing K of a library's designs without enumerating K-subsets: greedy construction, then swaps.

Enumerating the K-subsets of a library of n designs costs C(n, K) plans (160 designs: 6.7e5 triples,
4e9 five-sets), and planning one costs more the larger K. :func:`greedy_swap` instead builds the set
one robot at a time, each robot the design that minimises the objective of the robots chosen so
far (the target sets restricted to them: dropping robots relaxes every plan, so the partial
objective is a lower bound on the final one), from the ``n_starts`` best first designs; then a
swap search replaces one member by any other design, or (when the robots have identities: a fixed
target set) exchanges two members' places, while that improves. Cost per start: K n partial plans
to build, (K n + K(K-1)/2) full plans per swap pass; it grows as K^2 n, not C(n, K).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

__all__ = ["greedy_swap"]

_IMPROVE = 1e-9  # a move is taken when it lowers the objective by this fraction


def greedy_swap(cand: Sequence[int], k: int, J: Callable[[list[int], float], float], *, ordered: bool,
                n_starts: int = 2, screen: Callable[[list[int]], bool] | None = None,
                feasible_below: float = float("inf"), max_passes: int = 20) -> tuple[list[int], float, int]:
    """The best ordered K-list of ``cand`` found by greedy construction and swaps (module doc).

    ``J(S, cutoff)``: the objective of the ordered list S (len(S) <= k: the first len(S) robots),
    or any value >= ``cutoff`` when it is no better (so a plan that cannot win stops early);
    ``screen(S)``: a necessary condition for a feasible full list (a move that fails it is not
    planned once the current list's objective is below ``feasible_below``); ``ordered``: the robots
    have identities, so exchanges of two members are tried too. Returns (list, objective, swap passes)."""
    cand = [int(c) for c in cand]
    if len(cand) < k:
        raise ValueError(f"{len(cand)} candidates for {k} robots")
    firsts = sorted(cand, key=lambda c: J([c], float("inf")))[:max(1, n_starts)]
    best, bestJ, passes = None, float("inf"), 0
    for c0 in firsts:
        S = [c0]
        while len(S) < k:
            S.append(_argmin([S + [c] for c in cand if c not in S], J)[-1])
        S, JS, p = _swap(S, J(S, float("inf")), cand, J, ordered, screen, feasible_below, max_passes)
        passes += p
        if JS < bestJ:
            best, bestJ = S, JS
    return best, bestJ, passes


def _argmin(lists: list[list[int]], J: Callable[[list[int], float], float]) -> list[int]:
    best, bestJ = lists[0], J(lists[0], float("inf"))
    for T in lists[1:]:
        j = J(T, bestJ)
        if j < bestJ:
            best, bestJ = T, j
    return best


def _swap(S: list[int], JS: float, cand: list[int], J: Callable[[list[int], float], float], ordered: bool,
          screen: Callable[[list[int]], bool] | None, feasible_below: float,
          max_passes: int) -> tuple[list[int], float, int]:
    """First-improvement local search over replacements (and exchanges when ``ordered``)."""
    k = len(S)

    def moves():  # from the current S (it changes as moves are taken)
        for pos in range(k):
            for c in cand:
                if c not in S:
                    yield S[:pos] + [c] + S[pos + 1:]
        if ordered:
            for p in range(k):
                for q in range(p + 1, k):
                    T = S.copy()
                    T[p], T[q] = T[q], T[p]
                    yield T

    for n in range(1, max_passes + 1):
        improved = False
        for T in moves():
            if JS < feasible_below and screen is not None and not screen(T):
                continue
            j = J(T, JS * (1 - _IMPROVE))
            if j < JS * (1 - _IMPROVE):
                S, JS, improved = T, j, True
        if not improved:
            return S, JS, n
    return S, JS, max_passes

"""Object sets for clutter removal picked from single-object results, as the paper picked its
Set 1 and Set 2 (Section V-B): "16 objects from those who have grasping success rate above 0 for
all the compared models"; Set 1 held objects that fit the gripper well (6 of its 8 at 100% in
isolation for every model), Set 2 harder ones (2 of 8 at 100%).

Here: the objects every given scorer grasped at least once in isolation are ranked, easiest
first; Set 1 is the ``size`` easiest, Set 2 the ``size`` hardest of them (the same as the easiest
and the next ``size`` when exactly ``2 * size`` qualify, as in the paper). Ranking: mean success
rate over the scorers, then the lowest rate, then the name, so the choice is deterministic.

Input: ``summary["per_object"]`` of single-protocol runs (``cell run --protocol single``), one
per scorer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cell.errors import UserError


@dataclass(frozen=True)
class RankedObject:
    name: str
    rates: tuple[float | None, ...]  # per scorer, None where it never attempted the object
    eligible: bool  # rate > 0 for every scorer

    @property
    def mean(self) -> float:
        r = [x for x in self.rates if x is not None]
        return sum(r) / len(r) if r else 0.0

    @property
    def low(self) -> float:
        return min((x if x is not None else 0.0) for x in self.rates)


def rank_objects(summaries: dict[str, dict[str, Any]]) -> list[RankedObject]:
    names = sorted({n for s in summaries.values() for n in s.get("per_object", {}) if n != "unknown"})
    ranked = []
    for n in names:
        rates = tuple((s.get("per_object", {}).get(n) or {}).get("gsr") for s in summaries.values())
        ranked.append(RankedObject(n, rates, all(r is not None and r > 0 for r in rates)))
    return sorted(ranked, key=lambda o: (not o.eligible, -o.mean, -o.low, o.name))


def select_sets(summaries: dict[str, dict[str, Any]], size: int) -> tuple[list[str], list[str]]:
    """(Set 1, Set 2): the ``size`` easiest and the ``size`` hardest objects that every scorer
    grasped at least once; an error when fewer than ``2 * size`` qualify."""
    if size < 1:
        raise UserError(f"--sets {size}: a set needs at least one object")
    eligible = [o.name for o in rank_objects(summaries) if o.eligible]
    if len(eligible) < 2 * size:
        raise UserError(
            f"--sets {size}: two sets need {2 * size} objects grasped at least once by every scorer "
            f"({', '.join(summaries)}); only {len(eligible)} were"
        )
    return eligible[:size], eligible[-size:]

"""Grasp quality scoring: PointNetGPD, the GPD baseline, an antipodal heuristic, random."""

from cell.scoring.scorers import SCORER_NAMES, Scorer, make_scorer

__all__ = ["SCORER_NAMES", "Scorer", "make_scorer"]

"""Grasp geometry: the hand model, the closing-area crop, candidate sampling, collision checks."""

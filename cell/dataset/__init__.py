"""Grasp dataset with meticulous scores (paper Section IV-A): sampling, scoring, rendering, storage."""

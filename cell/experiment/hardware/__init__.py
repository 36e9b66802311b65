"""Hardware runs: clutter removal on a real cell (no simulator, no ground truth; VERIFY labels)."""

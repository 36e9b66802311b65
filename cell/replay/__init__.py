"""Reading back a run: the Rerun recording without a viewer, and re-simulating an attempt."""

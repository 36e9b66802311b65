"""The clutter-removal experiment above the supervisor: rounds and their scenes, the run folder,
parallel rounds and resume, metrics and reports; its simulated part (scenes, ground truth,
tidying, the floating hand) in ``cell.experiment.sim``."""

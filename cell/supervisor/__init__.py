"""The supervisor: the FSM that drives perception, sampling, scoring, planning and execution
through clutter-removal rounds, the run folder it writes and the metrics computed from it."""

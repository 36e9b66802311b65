"""Execution on the HAL: running a plan's stages, checking the hold (VERIFY), retreating home.

Nothing here knows a simulator: what the arm may touch is a ``ContactPolicy`` given from above.
"""

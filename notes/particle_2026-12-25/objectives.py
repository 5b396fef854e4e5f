"""Superseded by notes/particle_2026-12-25b/objectives.py (the same measurement, with the seeds directories as
arguments). The numbers of objectives.json here came from it run on that day's directories: policies/particle/{r3,
tr3,tr3xr3} (normalised observations), the 8 M-step and gamma-0.995 trial runs, and the raw-observation
tr3xr3 / tr3 / r3 seeds before they were shipped (labelled new-<variant>)."""

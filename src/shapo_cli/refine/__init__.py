"""Test-time refinement (ShAPO §3.5): codes, pose and scale of every object against the observed RGB-D frame.

``config`` (RefineConfig, presets), ``observe`` (masked depth points, free-space rays, support-plane columns,
sensor-hole targets), ``losses`` (per-object loss dicts), ``optimizer`` (named parameter groups, the loop,
rollback and flags), ``run`` (frames and files: what ``shapo optimize`` calls). The exact sphere/box priors
that the tests refine against live in ``tests/analytic.py``.
"""

"""Defaults of the simulation that the command line shows in its help.

Kept apart from ``model.py`` (MuJoCo, torch) so that building the ``genhoi``
argument parser imports neither.
"""

DEFAULT_DENSITY_KG_M3 = 500.0  # about wood; hollow objects are lighter (CLI --density)

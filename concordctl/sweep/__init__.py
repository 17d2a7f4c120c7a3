"""Sweeps: a grid of streams x learners x seeds as one resumable command (``concordctl sweep``).

``spec`` reads and expands sweep files, ``worker`` trains and evaluates one run, ``backends`` runs
them as local processes or Ray tasks, ``driver`` follows them and writes the report, ``progress``
holds the live table and the summary.  Ray is optional (the ``cluster`` extra).
"""

from concordctl.sweep.spec import Job, SweepSpec, expand, load_sweep, parse_sweep

__all__ = ["Job", "SweepSpec", "expand", "load_sweep", "parse_sweep"]

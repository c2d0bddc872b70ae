"""Conventions every other subpackage shares: motion parameters, flow layout, video I/O,
the data layout on disk, atomic writes, thread limits, errors and the method catalogue.

Nothing here imports Dagster or another synthstab subpackage.
"""

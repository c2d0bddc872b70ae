"""What the Dagster domains share (resources, partitions, method selection, the learned weights'
lineage and source, the asset checks' Dagster side, the Dask executor): the domains under
``pipeline/defs/`` import from here, never from each other."""

"""Dagster definitions: thin assets over the pure modules, one folder per domain."""

"""Reporting: the paper's tables and claims beside ours, and Rerun recordings of trajectories
and envelopes (pure; the report notebooks and ``pipeline.defs.reports`` call these).
"""

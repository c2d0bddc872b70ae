"""synthstab: video stabilization under adverse conditions, learned from synthetic data."""

__version__ = "0.1.0"

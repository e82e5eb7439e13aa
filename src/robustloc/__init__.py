"""robustloc: robust multi-view camera pose regression (RobustLoc, AAAI 2023)."""

__version__ = "0.1.0"

"""The formats ``supercav export`` writes (:mod:`.export`), in a module of their own so that
the command line's parser can offer them without importing NumPy and the study reader."""

__all__ = ["FORMATS"]

FORMATS = ("csv", "parquet", "netcdf", "mat")

"""bridgescan: the end-to-end inspection pipeline, the command line, the Rerun review and the report."""

__version__ = "0.1.0"

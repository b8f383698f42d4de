"""The HTML inspection report: `write_report(load_outputs(OUT))` writes OUT/report.html."""

from bridgescan.report.html import crop_of, write_report

__all__ = ["crop_of", "write_report"]

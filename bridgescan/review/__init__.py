"""Post-flight review in Rerun: `write_recording(load_outputs(OUT))` writes OUT/inspection.rrd."""

from bridgescan.review.outputs import CLASS_COLORS, RegistrationOutputs, load_outputs
from bridgescan.review.recording import blueprint, write_recording

__all__ = ["CLASS_COLORS", "RegistrationOutputs", "blueprint", "load_outputs", "write_recording"]

"""Key frames, place recognition, loop verification and a GTSAM pose graph."""

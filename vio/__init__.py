"""Stereo MSCKF visual-inertial odometry on EuRoC/ASL flight logs."""

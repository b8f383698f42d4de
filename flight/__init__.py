"""Inspection mission planning, QGroundControl .plan files, and flying over MAVLink."""

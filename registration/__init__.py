"""Stereo depth, map fusion, defects on the map, measurements, georeferencing and exports."""

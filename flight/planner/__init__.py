"""Inspection planning: target surfaces, structure scans and underside rows, reachability,
gap filling, safe transits, sorties, coverage analysis (see flight/planner/plan.py)."""

"""Mission items and their files: QGroundControl .plan, .waypoints (QGC WPL 110), MAVLink
MISSION_ITEM_INT, and the safety checks of a mission against the structure and the fence."""

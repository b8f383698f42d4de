"""The simulated bridge world: parametric concrete bridge, procedural textures, defects with exact
ground truth, distractors, lighting, ray casting, structure export and sky visibility."""

from sim.world.config import Anchor, BridgeGeometry, DefectConfig, LightingConfig, TextureConfig, WorldConfig
from sim.world.layout import Element, Face
from sim.world.world import BridgeWorld

__all__ = [
    "Anchor",
    "BridgeGeometry",
    "BridgeWorld",
    "DefectConfig",
    "Element",
    "Face",
    "LightingConfig",
    "TextureConfig",
    "WorldConfig",
]

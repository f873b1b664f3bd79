"""One frame of the scene as plain arrays in water space (no Blender types).

``addon/blender/scene.py`` fills these from Blender; the core, the GPU passes and the tests use
them directly, so everything below the scene reading can be tested without Blender.
"""

from dataclasses import dataclass, field

import numpy as np

from .light.lights import Light
from .water.water_space import WaterSpace


@dataclass
class WaterMesh:
    """The triangulated water surface: vertices (V, 3) m, triangles (T, 3), normals (V, 3)
    (Blender's smooth vertex normals); corner_normals (T, 3, 3): the custom split normals of
    each triangle's corners where the mesh has them (what Cycles shades with), else None."""

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    corner_normals: np.ndarray = None


@dataclass
class ReceiverMesh:
    """A receiver's triangles as corners: uv (T, 3, 2), positions (T, 3, 3) m, normals (T, 3, 3);
    albedo (3,) its diffuse reflectance (first material's base colour, else 0.8 grey)."""

    name: str
    uv: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    albedo: np.ndarray = field(default_factory=lambda: np.full(3, 0.8))
    casts_shadows: bool = True  # False for a virtual receiver (the projector map's plane)


@dataclass
class OccluderMesh:
    """An object that casts shadows but receives no bake: vertices (V, 3) m, triangles (T, 3)."""

    name: str
    vertices: np.ndarray
    triangles: np.ndarray


@dataclass
class SceneData:
    """One animation frame of the scene in water space, ready for the core."""

    space: WaterSpace
    water: WaterMesh
    receivers: list
    light: Light
    ior: float
    warnings: list = field(default_factory=list)
    occluders: list = field(default_factory=list)
    projected: list = field(default_factory=list)  # OccluderMesh of receivers lit by the projector map
    light_name: str = ""  # the light's Blender object name, for messages
    projection: object = None  # ``projector.Projection`` of the projector map's plane, when receivers are projected

    def light_flat_direction(self):
        """(3,) the light's refracted direction through flat water (``beams.flat_refraction``)."""
        from .light.beams import flat_refraction

        return flat_refraction(self.light, self.ior)

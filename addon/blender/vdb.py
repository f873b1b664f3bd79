"""OpenVDB files of the baked volume (``bake --volume``), through the ``openvdb`` Python module that
Blender ships (inside the bpy module it sits in Blender's own site-packages, which is put on
``sys.path`` here when needed; a Blender without it refuses ``--volume`` with one line).

One file a frame, ``VOLUME_FOLDER/FFFF.vdb``, with two RGB (Vec3S) fog-volume grids in world
coordinates (voxel centres at integer indices, ``core.water.volume_grid.VolumeGrid.index_to_world``):
``fluence`` φ in W/m² and ``scatter`` σ_s·φ/(4π) in W·m⁻³·sr⁻¹, the isotropic in-scattered
radiance per metre of view ray that ``materials.link_volume`` wires into a volume's emission.
"""

import os
import sys

import numpy as np

from ..core.errors import CausticInputError
from ..core.io.image_io import TEMP_PREFIX

VOLUME_FOLDER = "volume"
GRIDS = ("fluence", "scatter")


def openvdb_module():
    """Blender's ``openvdb`` module, or None when this Blender has none."""
    try:
        import openvdb
    except ImportError:
        pass
    else:
        return openvdb
    try:
        import bpy

        local = bpy.utils.resource_path("LOCAL")
    except (ImportError, AttributeError):
        return None
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    for folder in (os.path.join(local, "python", "lib", version, "site-packages"),
                   os.path.join(local, "python", "lib", "site-packages")):
        if os.path.isdir(folder) and folder not in sys.path:
            sys.path.append(folder)
    try:
        import openvdb
    except ImportError:
        return None
    return openvdb


def require_openvdb():
    """The ``openvdb`` module, or ``CausticInputError`` (one line) when Blender has none."""
    module = openvdb_module()
    if module is None:
        raise CausticInputError("--volume needs Blender's openvdb Python module, which this Blender does not have "
                                "(bake without --volume, or use an official Blender build)")
    return module


def write_volume(path, grid, medium):
    """Write ``grid`` (a ``VolumeGrid``) and its σ_s·φ/(4π) through ``medium`` to ``path``
    (atomically: a temporary file renamed into place). Returns what bake.json records."""
    vdb = require_openvdb()
    rows = grid.index_to_world().T.tolist()  # OpenVDB: row vectors, the translation in the last row
    grids = []
    for name, values in (("fluence", grid.fluence), ("scatter", grid.scatter(medium))):
        vgrid = vdb.Vec3SGrid()
        vgrid.copyFromArray(np.ascontiguousarray(values, dtype=np.float32))
        vgrid.transform = vdb.createLinearTransform(rows)
        vgrid.name = name
        vgrid.gridClass = vdb.GridClass.FOG_VOLUME
        grids.append(vgrid)
    folder = os.path.dirname(path)
    os.makedirs(folder, exist_ok=True)
    temporary = os.path.join(folder, f"{TEMP_PREFIX}{os.path.basename(path)}")
    vdb.write(temporary, grids)
    os.replace(temporary, path)
    return {"vdb": path, "grids": list(GRIDS), "voxel_m": grid.voxel, "shape": [int(n) for n in grid.shape],
            "max_fluence": float(grid.fluence.max(initial=0.0))}


def read_volume(path, name, shape=None):
    """(values (nx, ny, nz, 3) float32 from index (0, 0, 0), (4, 4) index → world map) of grid
    ``name`` in ``path`` (tests, checks); ``shape``: the grid's (bake.json's ``shape``), default its
    active voxels' box."""
    vdb = require_openvdb()
    grid = vdb.read(path, name)
    if shape is None:
        shape = tuple(int(h) + 1 for h in grid.evalActiveVoxelBoundingBox()[1])
    values = np.zeros((*shape, 3), dtype=np.float32)
    grid.copyToArray(values, ijk=(0, 0, 0))
    matrix = np.array(grid.transform.indexToWorld((0, 0, 0)))  # translation
    axes = [np.array(grid.transform.indexToWorld(tuple(int(a == k) for a in range(3)))) - matrix for k in range(3)]
    full = np.eye(4)
    full[:3, :3] = np.stack(axes, axis=1)
    full[:3, 3] = matrix
    return values, full

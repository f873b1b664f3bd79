"""The frame build's cost-saving stages against their exact counterparts (core/frame_state.py).

Energy culling (``FrameOptions.energy_cull``) against keeping every beam, with the exact texel
integration of the issue's wave scene: the light it takes is what it reports, and it bounds the
image's error; the per-stage timing record names every stage that ran.
"""

import numpy as np
import pytest
from test_footprints import ISSUE_EXTENT, ISSUE_FIELD, ISSUE_TO_LIGHT, floor

from addon.core.frame_state import STAGES, FrameOptions, build_frame_state
from addon.core.mesh import vertex_normals
from addon.core.scene_data import ReceiverMesh, SceneData, WaterMesh
from addon.core.water.water_space import WaterSpace
from addon.pipeline import draw_uv
from helpers import IOR, rel_l1, sun
from reference.height_fields import grid_mesh


def wave_scene(n=80):
    """The issue's waves on an n² grid over 4×4 m, an 8×8 m floor 1 m down that catches every beam."""
    vertices, triangles = grid_mesh(ISSUE_FIELD, ISSUE_EXTENT, n)
    water = WaterMesh("Water", vertices, triangles, vertex_normals(vertices, triangles))
    uv, positions, shading = floor(-4.0, 4.0, -4.0, 4.0, 0.0)
    return SceneData(WaterSpace(np.zeros(3), np.eye(3)), water, [ReceiverMesh("Floor", uv, positions, shading)],
                     sun(ISSUE_TO_LIGHT), IOR)


@pytest.mark.parametrize("fraction", [1e-3, 1e-2])
def test_energy_culling_takes_what_it_reports(fraction):
    """Dropping the dimmest beams holding ≤ ``fraction`` of the flux: the record's flux is exactly
    the dropped beams' power and ≤ fraction of the total; the floor (which catches every beam)
    loses exactly that flux (1e-9 relative, exact integration conserves energy), so the image's
    rel-L1 against the unculled one equals the dropped share of the light (culling only removes
    light); with 0 nothing changes, bit for bit, and no record is made."""
    data = wave_scene()
    full = build_frame_state(data, FrameOptions(normals="cubic"), 0)
    culled = build_frame_state(data, FrameOptions(normals="cubic", energy_cull=fraction), 0)
    record = culled.passes["energy_cull"]
    assert "energy_cull" not in full.passes
    assert record["beams_dropped"] > 0 and len(culled.beams) == len(full.beams) - record["beams_dropped"]
    assert record["flux_dropped"] <= fraction * full.beams.power.sum() * (1 + 1e-12)
    assert record["flux_dropped"] == pytest.approx(full.beams.power.sum() - culled.beams.power.sum(), rel=1e-9)
    size, area = 128, (8.0 / 128) ** 2
    a, b = (draw_uv(s, 0, size).image[:, :, 0] for s in (full, culled))
    assert np.all(b <= a + 1e-12 * a.max())
    lost = (a.sum() - b.sum()) * area
    assert lost == pytest.approx(record["flux_dropped"], rel=1e-6)
    assert rel_l1(b, a) == pytest.approx(record["flux_dropped"] / (a.sum() * area), rel=1e-6)
    assert rel_l1(b, a) <= fraction * (1 + 1e-6)
    again = build_frame_state(data, FrameOptions(normals="cubic", energy_cull=0.0), 0)
    np.testing.assert_array_equal(again.beams.power, full.beams.power)


def test_timing_names_the_stages_that_ran():
    """``FrameState.timing``: seconds (≥ 0) for the stages that ran, in ``STAGES``; none for the rest."""
    state = build_frame_state(wave_scene(40), FrameOptions(normals="cubic", refine=2), 0)
    assert set(state.timing) <= set(STAGES)
    assert {"normals", "refine", "visibility", "beams", "hierarchy", "unreached", "underwater"} <= set(state.timing)
    assert all(v >= 0.0 for v in state.timing.values())
    plain = build_frame_state(wave_scene(40), FrameOptions(normals="mesh", shadows=False), 0)
    assert "refine" not in plain.timing and "visibility" not in plain.timing

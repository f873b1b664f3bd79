"""Issue 20 through the user's entry point: ``blender --command caustic_volumes bake`` on a
smooth-shaded UV sphere under flat water (tests/scenes/smooth_sphere.py), its EXR against the
analytic texel means of H·max(0, n̂_s·(−d))/|d_z| with Blender's own interpolated normals."""

import numpy as np
import pytest
from test_bake_cli import read_exr

from conftest import REPO_ROOT, run_blender
from helpers import IOR, rel_l1
from reference.photon_tracer import fresnel_transmittance, snell_refract
from reference.smooth_receivers import texel_means

pytestmark = pytest.mark.blender


def test_cli_bake_of_a_smooth_sphere_is_analytic(tmp_path):
    """Default bake (exact integration) at 128² texels: within 0.5% rel-L1 of the analytic means
    (white sun of 2 W/m²; every channel; 0.04% measured); the facet deposit the bake made before
    issue 20 is 2.4% off."""
    built = run_blender("-b", "--python", REPO_ROOT / "tests/scenes/smooth_sphere.py", "--", tmp_path)
    assert built.returncode == 0, built.stdout + built.stderr
    result = run_blender("--command", "caustic_volumes", "bake", tmp_path / "smooth_sphere.blend", "--frames", "1",
                         "--out", tmp_path / "out", "--resolution", "128", "--receivers", "Sphere")
    assert result.returncode == 0, result.stdout + result.stderr
    mesh = np.load(tmp_path / "smooth_sphere.npz")
    d, cos_i, cos_t = snell_refract(mesh["to_light"], np.array([0.0, 0.0, 1.0]), IOR)
    h = float(mesh["strength"]) * cos_i * fresnel_transmittance(cos_i, cos_t, IOR)
    reference, patch = texel_means(mesh["uv"], mesh["positions"], mesh["normals"], d, h, 128, 128, k=16)
    image = read_exr(tmp_path / "out" / "Sphere" / "0001.exr")
    assert image.shape == (128, 128, 3)
    assert np.isfinite(image).all()
    inside = patch > 0.0
    for channel in range(3):
        error = rel_l1(np.where(inside, image[:, :, channel], 0.0), reference)
        print(f"channel {channel}: rel-L1 {error:.5f}")
        assert error <= 0.005, (channel, error)

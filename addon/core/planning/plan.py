"""The per-frame plan: which optional stages run, and why the others need not (numpy only).

"Leave out what a given scene does not need": every skip below changes nothing visible
(bit-identical output) except ``mode``, which is within ``MODE_TOLERANCE``. Each stage can be
forced on (``FORCEABLE``, ``--force``), so a skip can always be checked against running it.

- ``reuse``: a frame whose evaluated inputs (a fingerprint of the water, light, receivers,
  occluders and settings) equal the previous frame's gets that frame's files (hard links) and
  no work at all (``addon/commands/bake.py``).
- ``unreached``: beams whose parent beams reach no receiver's box are dropped before anything
  is uploaded or drawn (``frame_state``).
- ``unlit``: a receiver no beam reaches is written as zeros without evaluation (``bake_frame``).
- ``light_visibility``: no ray from the water to the light where no occluder overlaps the water
  in the light's view (the paper's own suggestion).
- ``underwater``: no underwater shadow rays where no object lies between the water and another.
- ``mode``: ``auto`` takes ``intensity`` (one light sum per point instead of four: the CPU point
  kernel skips the light vectors) where the receivers are so nearly parallel to the water that
  it equals ``vector`` within ``MODE_TOLERANCE``, else ``vector``. With exact texel integration
  the mode plays no part.
"""

import numpy as np

FORCEABLE = ("reuse", "unreached", "unlit", "light_visibility", "underwater", "mode", "shadow_cull")
MODE_TOLERANCE = 1e-3  # relative bound on |E_intensity − E_vector| / E for mode auto to pick intensity


def parse_force(text):
    """The stages of a ``--force`` value: 'all' or a comma list of ``FORCEABLE`` names."""
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    if names == ["all"]:
        return frozenset(FORCEABLE)
    unknown = [n for n in names if n not in FORCEABLE]
    if unknown:
        raise ValueError(f"unknown stage(s) {', '.join(unknown)}: choose from {', '.join(FORCEABLE)} or all")
    return frozenset(names)


def choose_mode(requested, beams, receivers, integration, force=frozenset()):
    """(mode, reason) for a frame: ``requested`` vector or intensity as given; ``auto`` picks
    intensity where it equals vector within ``MODE_TOLERANCE``.

    The two differ by Σ H·N_xy·(s_flat − s) over the beams reaching a point (PHYSICS.md: s the
    refracted direction's slope d.xy/d.z, N the receiver's unit normal), so
    |E_i − E_v| / E ≤ sin(α)·max|s − s_flat| / cos(α) with α the receivers' largest tilt from
    the water's up: both factors come from this frame's data.
    """
    if requested != "auto":
        return requested, "as asked"
    if integration == "exact":
        return "vector", "exact texel integration: the mode plays no part"
    if "mode" in force:
        return "vector", "forced: vector (the exact one) without choosing"
    normals = [np.asarray(r.normals, dtype=np.float64).reshape(-1, 3) for r in receivers]
    cos = min((float(np.clip(n[:, 2], -1.0, 1.0).min()) for n in normals if len(n)), default=1.0)
    if cos <= 0.0:
        return "vector", "a receiver faces sideways or down: vector (exact on walls)"
    tilt = np.sqrt(max(0.0, 1.0 - cos * cos)) / cos
    spread = float(np.abs(beams.slope - beams.flat_direction[:2] / beams.flat_direction[2]).max()) \
        if len(beams) else 0.0
    bound = tilt * spread
    if bound <= MODE_TOLERANCE:
        return "intensity", (f"receivers within {np.degrees(np.arctan(tilt)):.2f}° of level: intensity equals "
                             f"vector within {bound:.1e} ≤ {MODE_TOLERANCE:g}")
    return "vector", f"receivers tilt up to {np.degrees(np.arctan(tilt)):.1f}°: intensity could differ by {bound:.1e}"

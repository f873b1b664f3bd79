"""Water as a participating medium (numpy only): absorption along the beams and the light
shafts seen in it (PHYSICS.md, "Water as a medium").

Coefficients are per colour channel (R, G, B), in 1/m: absorption σ_a, scattering σ_s,
extinction σ_t = σ_a + σ_s; the Henyey–Greenstein anisotropy g lies in (−1, 1).

* **Caustics.** Light refracted at a surface point and arriving at a receiver point x after a
  path of length L = (z_surface − z)/|d_z| in the water (d the refracted direction interpolated
  at x's barycentrics in the beam, z_surface the water triangle's height there) is multiplied
  by exp(−σ_t·L) per channel: single scattering, so light scattered out of the beam is lost
  to it. The point kernels evaluate L at each point exactly.
* **Light shafts** (``shaft_radiance``): the radiance single-scattered towards the camera
  along a view ray x(s) = o + s·v̂, s ∈ [0, s_max] (s_max: the receiver or occluder the ray
  ends on), summed over the beams:

      L_v = Σ_beams ∫_{segment inside the beam} σ_s·p(cos θ)·E⊥(x)·exp(−σ_t·(L_b(x) + s_w(s))) ds

  with E⊥ = Φ/(|a(z)|·|d_z|) the beam's flux density normal to its direction, L_b the beam's
  path to x, s_w(s) the view ray's length in the water up to s, cos θ = d̂·(−v̂) and
  p = (1 − g²)/(4π(1 + g² − 2g·cos θ)^{3/2}) (1/sr). Units: W·m⁻²·sr⁻¹ per W/m² of light
  colour (the RGB result is already multiplied by the beams' colour).

  The segment inside a beam is exact for the beam's linear cross-section: along the ray each
  of the three edge functions of q₀q₁q₂(z) is a quadratic in s, so its roots (with the beam's
  top plane, its lowest drawn height and [0, s_max]) split the ray into pieces that are each
  wholly inside or outside. Approximations, each stated where it is made: the beam's top is the
  plane through its water triangle's corners (exact on flat water; the point kernel's top is
  z ≤ Σ bᵢ·pᵢ.z, which differs by second order in the triangle's size); the view ray's path in
  the water is measured from the water's mean plane z = ``surface_z`` (waves' amplitude times σ_t
  relative error); the integral over each inside piece is Gauss–Legendre of ``GAUSS_NODES``
  nodes on the exact integrand (exact for polynomials of degree 2·nodes − 1; on flat water,
  whose integrand is one exponential, the relative error is below (σ_t·Δs)⁸/10⁶ for a piece of
  length Δs). The flux density uses the point kernel's floor on |a(z)| (``beams.MAX_CONCENTRATION``).
"""

import math
from dataclasses import dataclass

import numpy as np

from ..errors import CausticInputError
from ..light.beams import EDGES

CHANNELS = 3
# Pure water's absorption, 1/m, at roughly 650, 550 and 450 nm (Pope & Fry 1997): red first.
PURE_WATER_ABSORPTION = (0.45, 0.07, 0.02)
# A receiver whose least path through the water leaves less than this share of the light in
# every channel is reported as unlit by the medium.
DARK = 1e-6
GAUSS_NODES = 4
MIN_DZ = 1e-6  # |d_z| floor (beams' rays are steeper than beams.MIN_DOWNWARD anyway)
FAR = 1e30  # s_max of a view ray that meets nothing (m)
MEDIUM_NODES = ("ShaderNodeVolumeAbsorption", "ShaderNodeVolumePrincipled")


@dataclass(frozen=True)
class Medium:
    """A homogeneous water medium: ``absorption`` σ_a and ``scattering`` σ_s, (3,) float64
    1/m per RGB channel, ``anisotropy`` g (Henyey–Greenstein, dimensionless, in (−1, 1)).
    Build it with ``check_medium`` (which refuses bad values)."""

    absorption: tuple = (0.0, 0.0, 0.0)
    scattering: tuple = (0.0, 0.0, 0.0)
    anisotropy: float = 0.0

    @property
    def extinction(self):
        """σ_t = σ_a + σ_s, (3,) 1/m."""
        return np.asarray(self.absorption, dtype=np.float64) + np.asarray(self.scattering, dtype=np.float64)

    @property
    def clear(self):
        """True when nothing is absorbed or scattered (today's results, bit for bit)."""
        return not np.any(self.extinction > 0.0)

    @property
    def scatters(self):
        return bool(np.any(np.asarray(self.scattering, dtype=np.float64) > 0.0))

    def transmittance(self, length):
        """exp(−σ_t·L) per channel, shape length.shape + (3,), for path lengths ``length`` (m, ≥ 0;
        negative lengths count as 0, so a point above the water is not brightened)."""
        length = np.maximum(np.asarray(length, dtype=np.float64), 0.0)
        return np.exp(-length[..., None] * self.extinction)


CLEAR = Medium()


def _channels(value, name, allow_zero=True):
    """(3,) float64 from one value or 3, refused with one line naming ``name``."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CausticInputError(f"medium: {name} must be numbers (1/m), got {value!r}") from None
    if array.ndim == 0 or array.shape == (1,):
        array = np.full(CHANNELS, float(array.reshape(-1)[0]))
    if array.shape != (CHANNELS,):
        raise CausticInputError(f"medium: {name} needs {CHANNELS} values (R, G, B in 1/m), got {array.size}")
    if not np.all(np.isfinite(array)):
        raise CausticInputError(f"medium: {name} must be finite (1/m), got {array.tolist()}")
    if np.any(array < 0.0):
        raise CausticInputError(f"medium: {name} cannot be negative (1/m), got {array.tolist()}")
    return array


def check_medium(absorption=(0.0, 0.0, 0.0), scattering=(0.0, 0.0, 0.0), anisotropy=0.0):
    """The ``Medium`` of these settings, or ``CausticInputError`` with one line naming the
    setting: coefficients (1/m; a scalar, or R, G, B) negative, NaN, infinite or of the wrong
    length; an anisotropy g outside (−1, 1) or not finite."""
    a = _channels(absorption, "absorption")
    s = _channels(scattering, "scattering")
    try:
        g = float(anisotropy)
    except (TypeError, ValueError):
        raise CausticInputError(f"medium: anisotropy must be a number in (-1, 1), got {anisotropy!r}") from None
    if not (math.isfinite(g) and -1.0 < g < 1.0):
        raise CausticInputError(f"medium: anisotropy must lie strictly between -1 and 1, got {anisotropy!r}")
    return Medium(tuple(a.tolist()), tuple(s.tolist()), g)


def medium_from_material(node_type, colour, density, absorption_colour=(0.0, 0.0, 0.0), anisotropy=0.0,
                         scattering=(0.0, 0.0, 0.0)):
    """The ``Medium`` of a Blender volume node, as Cycles defines it (``svm_node_closure_volume``,
    ``svm_node_principled_volume``), colours linear RGB, density ρ in 1/m:

    * ``ShaderNodeVolumeAbsorption`` (Color c, Density ρ): σ_a = ρ·(1 − c), no scattering
      (``scattering``/``anisotropy`` may add a separate scatter, e.g. a Volume Scatter node's
      ρ·colour and g);
    * ``ShaderNodeVolumePrincipled`` (Color c, Density ρ, Absorption Color a, Anisotropy g):
      σ_s = ρ·c and σ_a = ρ·max(1 − c, 0)·max(1 − √a, 0).

    Colours are clamped to [0, 1]. ``CausticInputError`` for another node type or a bad value
    (one line naming it)."""
    if node_type not in MEDIUM_NODES:
        raise CausticInputError(f"medium: a {node_type} node does not define water absorption "
                                f"(use {' or '.join(MEDIUM_NODES)})")
    c = np.clip(_channels(colour, "volume colour"), 0.0, 1.0)
    try:
        rho = float(density)
    except (TypeError, ValueError):
        raise CausticInputError(f"medium: density must be a number (1/m), got {density!r}") from None
    if not (math.isfinite(rho) and rho >= 0.0):
        raise CausticInputError(f"medium: density must be finite and not negative (1/m), got {density!r}")
    if node_type == "ShaderNodeVolumeAbsorption":
        return check_medium(rho * (1.0 - c), scattering, anisotropy)
    a = np.clip(_channels(absorption_colour, "absorption colour"), 0.0, 1.0)
    return check_medium(rho * (1.0 - c) * (1.0 - np.sqrt(a)), rho * c, anisotropy)


def henyey_greenstein(cos_theta, g):
    """Henyey–Greenstein phase function p(cos θ) (1/sr), normalised over the sphere;
    cos θ = d̂_light·(−v̂) (1: the camera looks straight into the light)."""
    cos_theta = np.clip(np.asarray(cos_theta, dtype=np.float64), -1.0, 1.0)
    g = float(g)
    denom = np.maximum(1.0 + g * g - 2.0 * g * cos_theta, 1e-12)
    return (1.0 - g * g) / (4.0 * math.pi * denom * np.sqrt(denom))


def path_length(z_surface, z, d_z):
    """L = (z_surface − z)/|d_z| (m), the refracted ray's length in the water from its surface
    point at height z_surface down to height z; 0 above the surface; |d_z| floored at MIN_DZ."""
    drop = np.maximum(np.asarray(z_surface, dtype=np.float64) - np.asarray(z, dtype=np.float64), 0.0)
    return drop / np.maximum(np.abs(np.asarray(d_z, dtype=np.float64)), MIN_DZ)


def beam_transmittance(medium, bary, top_z, z, d_z):
    """(n, 3) exp(−σ_t·L) for pairs at barycentrics ``bary`` (n, 3) of beams with corner heights
    ``top_z`` (n, 3) m, point heights ``z`` (n,) m and interpolated refracted d_z (n,)."""
    surface = np.sum(bary * top_z, axis=1)
    return medium.transmittance(path_length(surface, z, d_z))


def unlit_by_medium(medium, water_z_min, receiver_name, receiver_z_max):
    """A warning when the medium leaves no light on a receiver (str), else None: its highest
    point lies at least L = water_z_min − receiver_z_max (m) below the water's lowest point,
    every path to it is at least L long (|d_z| ≤ 1), and exp(−σ_t·L) < DARK in every channel."""
    length = float(water_z_min) - float(receiver_z_max)
    if medium.clear or length <= 0.0:
        return None
    kept = medium.transmittance(np.array(length))
    if np.all(kept < DARK):
        sigma = ", ".join(f"{v:.3g}" for v in medium.extinction)
        return (f"{receiver_name}: the water's medium absorbs its light (σ_t = {sigma} /m over at least "
                f"{length:.3g} m of water leaves less than {DARK:g} of it in every channel)")
    return None


# ---------------------------------------------------------------------------------------------
# Light shafts: single scattering along view rays (CPU reference of gpu_backend/shafts.py)

def view_entry(origins, directions, surface_z=0.0):
    """(R,) the distance s (m) at which each view ray x(s) = o + s·v̂ enters the water below the
    mean plane z = ``surface_z``: 0 for a camera under it, FAR for a ray that never goes down into it."""
    o_z = np.asarray(origins, dtype=np.float64)[:, 2]
    v_z = np.asarray(directions, dtype=np.float64)[:, 2]
    above = o_z > surface_z
    with np.errstate(divide="ignore", invalid="ignore"):
        entry = np.where(v_z < 0.0, (o_z - surface_z) / np.where(v_z < 0.0, -v_z, 1.0), FAR)
    return np.where(above, np.minimum(entry, FAR), 0.0)


def view_transmittance(medium, origins, directions, s_max, surface_z=0.0):
    """(R, 3) exp(−σ_t·s_w): what reaches the camera of the radiance leaving the point where each
    view ray ends (s_max, m), s_w its path below the mean plane z = ``surface_z`` (the receivers'
    caustics seen through the water)."""
    entry = view_entry(origins, directions, surface_z)
    return medium.transmittance(np.maximum(np.asarray(s_max, dtype=np.float64) - entry, 0.0))


def _gauss(nodes):
    x, w = np.polynomial.legendre.leggauss(int(nodes))
    return x, w


def _quadratic_roots(c0, c1, c2):
    """(n, 2) real roots of c0 + c1·s + c2·s² (NaN where none); the stable form, so c2 = 0 gives
    the linear root in the second column."""
    disc = c1 * c1 - 4.0 * c2 * c0
    ok = disc >= 0.0
    root = np.sqrt(np.where(ok, disc, 0.0))
    q = -0.5 * (c1 + np.where(c1 >= 0.0, root, -root))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(ok & (c2 != 0.0), q / np.where(c2 != 0.0, c2, 1.0), np.nan)
        r2 = np.where(ok & (q != 0.0), c0 / np.where(q != 0.0, q, 1.0), np.nan)
    return np.stack([r1, r2], axis=1)


def _ray_beam_terms(beams, rows, o, v):
    """Per pair (ray o, v; beam ``rows``): A_i, B_i (n, 3, 2) with q_i(z(s)) − x(s).xy = A_i + s·B_i."""
    offset, slope = beams.offset[rows], beams.slope[rows]
    a = offset + slope * o[:, None, 2:3] - o[:, None, :2]
    b = slope * v[:, None, 2:3] - v[:, None, :2]
    return a, b


def _cross(p, q):
    return p[..., 0] * q[..., 1] - p[..., 1] * q[..., 0]


def _edges_at(a, b, s):
    """(n, k, 3) edge functions e_k at parameters s (n, k) of pairs with terms a, b (n, 3, 2)."""
    r = a[:, None] + s[..., None, None] * b[:, None]  # (n, k, 3, 2)
    return np.stack([_cross(r[:, :, i], r[:, :, j]) for i, j in EDGES], axis=-1)


def segment_pieces(beams, rows, origins, directions, s_lo, s_hi, z_lo, heights=None):
    """The pieces of each pair's view ray inside its beam (exact for the linear cross-section).

    Pairs: beam ``rows`` (n,) and rays (n, 3) origins, unit directions, over s ∈ [s_lo, s_hi] (n,)
    (m), the beam drawn down to z_lo (n,) m and up to the plane of its water triangle. Returns
    (start, stop) (n, 7) with stop ≤ start where a piece is empty: the sub-intervals between the
    roots of the three quadratic edge functions that lie inside all three. ``heights`` (n, 3) m:
    the corners' blocking heights (underwater shadows), where the ray crosses them is cut too
    (n, 10 pieces), so each piece has one lit share."""
    o, v = origins, directions
    top = beams.top[rows]
    normal = np.cross(top[:, 1] - top[:, 0], top[:, 2] - top[:, 0])
    normal *= np.where(normal[:, 2:3] < 0.0, -1.0, 1.0)
    alpha = np.sum(normal * (o - top[:, 0]), axis=1)
    beta = np.sum(normal * v, axis=1)  # below the top plane: alpha + beta·s ≤ 0
    with np.errstate(divide="ignore", invalid="ignore"):
        cut = -alpha / np.where(beta != 0.0, beta, 1.0)
        lo = np.where(beta < 0.0, np.maximum(s_lo, cut), s_lo)
        hi = np.where(beta > 0.0, np.minimum(s_hi, cut), s_hi)
        hi = np.where((beta == 0.0) & (alpha > 0.0), -np.inf, hi)
        cut = (z_lo - o[:, 2]) / np.where(v[:, 2] != 0.0, v[:, 2], 1.0)  # z ≥ z_lo
    lo = np.where(v[:, 2] > 0.0, np.maximum(lo, cut), lo)
    hi = np.where(v[:, 2] < 0.0, np.minimum(hi, cut), hi)
    hi = np.where((v[:, 2] == 0.0) & (o[:, 2] < z_lo), -np.inf, hi)
    a, b = _ray_beam_terms(beams, rows, o, v)
    roots = []
    for i, j in EDGES:
        c0 = _cross(a[:, i], a[:, j])
        c1 = _cross(a[:, i], b[:, j]) + _cross(b[:, i], a[:, j])
        c2 = _cross(b[:, i], b[:, j])
        roots.append(_quadratic_roots(c0, c1, c2))
    if heights is not None:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            roots.append(np.where(v[:, 2:3] != 0.0, (heights - o[:, 2:3]) / np.where(v[:, 2:3] != 0.0, v[:, 2:3], 1.0),
                                  np.nan))
    cuts = np.concatenate(roots, axis=1)  # (n, 6), or (n, 9) with heights
    cuts = np.where(np.isfinite(cuts), np.clip(cuts, lo[:, None], np.maximum(hi, lo)[:, None]), lo[:, None])
    points = np.sort(np.concatenate([lo[:, None], cuts, np.maximum(hi, lo)[:, None]], axis=1), axis=1)  # (n, 8)
    start, stop = points[:, :-1], points[:, 1:]
    e = _edges_at(a, b, 0.5 * (start + stop))
    inside = (np.all(e > 0.0, axis=2) | np.all(e < 0.0, axis=2)) & (stop > start)
    return start, np.where(inside, stop, start)


def _integrand(beams, rows, o, v, s, entry, medium, heights=None, bias=0.0):
    """(n, k, 3) σ_s·p·E⊥·exp(−σ_t·(L_b + s_w)) per unit light colour at parameters s (n, k);
    ``heights`` (n, 3): H times the lit share Σ bᵢ·[z ≥ hᵢ − bias] (underwater shadows)."""
    a, b = _ray_beam_terms(beams, rows, o, v)
    e = _edges_at(a, b, s)  # (n, k, 3)
    area2 = e.sum(axis=2)
    bary = e / np.where(area2 != 0.0, area2, 1.0)[..., None]
    area = np.maximum(0.5 * np.abs(area2), beams.area_floor()[rows][:, None])
    h = beams.power[rows][:, None] / area
    z = o[:, None, 2] + s * v[:, None, 2]
    if heights is not None:  # pairs with every corner lit keep H exactly
        lit = z[..., None] >= heights[:, None, :] - bias
        h = h * np.where(lit.all(axis=2), 1.0, np.sum(bary * lit, axis=2))
    d = np.einsum("nki,nij->nkj", bary, beams.directions[rows])
    d /= np.maximum(np.linalg.norm(d, axis=2, keepdims=True), 1e-300)
    dz = np.maximum(-d[..., 2], MIN_DZ)
    surface = np.einsum("nki,ni->nk", bary, beams.top[rows][:, :, 2])
    length = np.maximum(surface - z, 0.0) / dz + np.maximum(s - entry[:, None], 0.0)
    phase = henyey_greenstein(-np.einsum("nkj,nj->nk", d, v), medium.anisotropy)
    scattering = np.asarray(medium.scattering, dtype=np.float64)
    value = (h / dz * phase)[..., None] * scattering * np.exp(-length[..., None] * medium.extinction)
    return np.where((area2 != 0.0)[..., None], value, 0.0)


def shaft_pairs(beams, origins, directions, s_lo, s_hi, z_lo):
    """Candidate (ray, beam) pairs whose segment [s_lo, s_hi] meets the beam's box between z_lo
    and its top (slab test, vectorised per chunk of rays). Returns (ray_idx, beam_idx)."""
    top_z = beams.top[:, :, 2].max(axis=1)
    q_lo = beams.cross_section(z_lo)
    q_hi = beams.cross_section(top_z)
    q = np.concatenate([q_lo, q_hi], axis=1)
    box_lo = np.column_stack([q.min(axis=1), np.full(len(beams), z_lo)])
    box_hi = np.column_stack([q.max(axis=1), top_z])
    rays, found = [], []
    step = max(1, 4_000_000 // max(len(beams), 1))
    for r0 in range(0, len(origins), step):
        o, v = origins[r0:r0 + step, None, :], directions[r0:r0 + step, None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / np.where(v != 0.0, v, 1e-300)
            t0, t1 = (box_lo[None] - o) * inv, (box_hi[None] - o) * inv
        near = np.maximum(np.minimum(t0, t1).max(axis=2), s_lo[r0:r0 + step, None])
        far = np.minimum(np.maximum(t0, t1).min(axis=2), s_hi[r0:r0 + step, None])
        ray, beam = np.nonzero(near <= far)
        rays.append(ray + r0)
        found.append(beam)
    return np.concatenate(rays), np.concatenate(found)


def shaft_radiance(beams, origins, directions, s_max, medium, surface_z=0.0, z_bottom=None, nodes=GAUSS_NODES,
                   pair_budget=100_000, s_min=0.0, blocked_below=None, bias=0.0):
    """In-scattered radiance (R, 3) RGB, W·m⁻²·sr⁻¹, along view rays: the module docstring's L_v.

    beams: a ``BeamSet`` in water space; origins (R, 3) m and unit directions (R, 3) of the view
    rays (the eye, or for an orthographic camera the near plane's point); s_max (R,) m, where
    each ray ends on a receiver or occluder (``FAR`` for none); medium: a ``Medium`` (nothing is
    scattered when σ_s = 0); surface_z: the water's mean plane (m), from which the view ray's own
    path in the water is counted; z_bottom: the beams' lowest height (m; default: the lowest
    end of the rays' segments, so the beams reach every point the rays do).
    nodes: Gauss–Legendre nodes per inside piece; pair_budget: pairs evaluated at once; s_min
    (R,) or scalar, m: where each ray starts scattering (a camera's near clipping plane; the view
    path's attenuation still counts from s = 0). blocked_below: (M, 3) heights (m) aligned with
    ``beams`` below which each corner's light is blocked in the water (underwater shadows:
    ``state.reach.corner_heights(rows, -1)``, a point on no object), or None; bias (m): the
    tolerance of that test (``shadows.reach_bias``).
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    count = len(origins)
    out = np.zeros((count, 3))
    if not count or not len(beams) or not medium.scatters:
        return out
    s_max = np.minimum(np.broadcast_to(np.asarray(s_max, dtype=np.float64), (count,)), FAR)
    top = float(beams.top[:, :, 2].max())
    v_z = directions[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        to_top = (top - origins[:, 2]) / np.where(v_z != 0.0, v_z, 1.0)
    s_lo = np.where((origins[:, 2] > top) & (v_z < 0.0), to_top, 0.0)
    s_lo = np.maximum(s_lo, np.broadcast_to(np.asarray(s_min, dtype=np.float64), (count,)))
    s_lo = np.where((origins[:, 2] > top) & (v_z >= 0.0), FAR, s_lo)
    s_hi = np.where((origins[:, 2] <= top) & (v_z > 0.0), np.minimum(s_max, to_top), s_max)
    if z_bottom is None:
        ends = origins[:, 2] + np.where(np.isfinite(s_hi) & (s_hi < FAR), s_hi, 0.0) * v_z
        z_bottom = float(min(ends.min(), origins[:, 2].min()))
    with np.errstate(divide="ignore", invalid="ignore"):
        to_bottom = (z_bottom - origins[:, 2]) / np.where(v_z < 0.0, v_z, -1.0)
    s_hi = np.where(v_z < 0.0, np.minimum(s_hi, to_bottom), s_hi)
    live = s_hi > s_lo
    if not live.any():
        return out
    ray_idx, beam_idx = shaft_pairs(beams, origins, directions, np.where(live, s_lo, FAR),
                                    np.where(live, s_hi, -FAR), float(z_bottom))
    entry = view_entry(origins, directions, surface_z)
    xi, wi = _gauss(nodes)
    colour = np.asarray(beams.colour, dtype=np.float64)
    for p0 in range(0, len(ray_idx), pair_budget):
        r, m = ray_idx[p0:p0 + pair_budget], beam_idx[p0:p0 + pair_budget]
        o, v = origins[r], directions[r]
        heights = None if blocked_below is None else np.asarray(blocked_below, dtype=np.float64)[m]
        start, stop = segment_pieces(beams, m, o, v, s_lo[r], s_hi[r], np.full(len(r), float(z_bottom)),
                                     None if heights is None else heights - bias)
        pair, piece = np.nonzero(stop > start)
        if not len(pair):
            continue
        half = 0.5 * (stop[pair, piece] - start[pair, piece])
        mid = 0.5 * (stop[pair, piece] + start[pair, piece])
        s = mid[:, None] + half[:, None] * xi[None, :]
        rows = m[pair]
        value = _integrand(beams, rows, o[pair], v[pair], s, entry[r[pair]], medium,
                           None if heights is None else heights[pair], bias)  # (n, nodes, 3)
        total = np.einsum("nkc,k->nc", value, wi) * half[:, None]
        for c in range(3):
            out[:, c] += np.bincount(r[pair], weights=total[:, c], minlength=count)
    return out * colour[None, :]


def medium_warnings(medium, beams, receivers):
    """``unlit_by_medium`` for every receiver (``ReceiverMesh`` list, water space) under the water
    of ``beams`` (its lowest surface point: the beams' lowest corner), as a list of warnings."""
    if medium.clear or not len(beams):
        return []
    water_z_min = float(beams.top[:, :, 2].min())
    found = (unlit_by_medium(medium, water_z_min, r.name, float(np.max(r.positions[..., 2]))) for r in receivers)
    return [w for w in found if w is not None]


def absorption_weight(medium, beams, channel):
    """A centroid weight for ``footprints.integrate_texels(weights=...)``: f(sites) → (m,)
    exp(−σ_t[channel]·L) at each clipped footprint polygon's centroid, L the refracted path (m) from
    the water to it: the sites' ``path_length`` ((z_surface − z)/|d_z| along the ray through the
    kept part's β centroid) where they carry it, else the path back along the light's direction to
    the plane of the beam's water triangle (the same on flat water). L is linear across a
    footprint, so its centroid value is exact to second order. ``beams``: the ``BeamSet`` being
    integrated (the sites' ``beam`` rows index it)."""
    sigma = float(medium.extinction[channel])

    def weight(sites):
        given = getattr(sites, "path_length", None)
        if given is not None:
            return np.exp(-sigma * np.maximum(np.asarray(given, dtype=np.float64), 0.0))
        top = beams.top[sites.beam]
        normal = np.cross(top[:, 1] - top[:, 0], top[:, 2] - top[:, 0])
        normal *= np.where(normal[:, 2:3] < 0.0, -1.0, 1.0)
        rise = np.sum(normal * (top[:, 0] - sites.point), axis=1)  # n·(p₀ − x) ≥ 0 below the water
        toward = -np.sum(normal * sites.direction, axis=1)  # n·(−d) > 0 for light going down
        length = np.divide(np.maximum(rise, 0.0), toward, out=np.zeros(len(rise)), where=toward > 1e-12)
        return np.exp(-sigma * length)
    return weight


@dataclass
class AbsorbedTexels:
    """A receiver's box-filtered bake through an absorbing medium, per unit light colour:
    irradiance (H·W, 3) W/m² per channel, patch_area (H·W,) m², flux (3,) W, pairs."""

    irradiance: np.ndarray
    patch_area: np.ndarray
    flux: np.ndarray
    pairs: int


def integrate_texels_absorbed(beams, uv, positions, normals, width, height, medium, **options):
    """``footprints.integrate_texels`` with each footprint polygon's flux times exp(−σ_t·L) at its
    centroid (``absorption_weight``), per channel: one integration per distinct extinction value
    (a grey medium costs one, a coloured one three). options: as ``integrate_texels`` (its own
    ``weights`` are kept, applied too). Returns ``AbsorbedTexels``."""
    from ..receivers.footprints import integrate_texels

    extra = tuple(options.pop("weights", ()))
    sigma = medium.extinction
    done, per_channel = {}, []
    for channel in range(CHANNELS):
        key = float(sigma[channel])
        if key not in done:
            done[key] = integrate_texels(beams, uv, positions, normals, width, height,
                                         weights=(absorption_weight(medium, beams, channel), *extra), **options)
        per_channel.append(done[key])
    first = per_channel[0]
    return AbsorbedTexels(np.stack([r.irradiance for r in per_channel], axis=1), first.patch_area,
                          np.array([r.flux for r in per_channel]), sum(r.pairs for r in done.values()))

"""Why a frame or a receiver gets no light, found from the data (numpy only).

Each function returns warnings naming the object at fault (strings) or raises
``CausticInputError``; none changes its inputs. ``addon.pipeline.prepare`` adds
``frame_warnings`` to a frame's warnings, and ``addon.commands.bake.bake_frame`` asks
``unlit_receiver`` about every receiver whose bake is all zero.
"""

import math

import numpy as np

from ..errors import CausticInputError
from ..light.beams import MIN_DOWNWARD
from ..light.optics import refract_into_water
from ..mesh import triangle_area_vectors

FLOAT32_MAX = float(np.finfo(np.float32).max)  # 3.4e38: the largest value an EXR texel can hold
DEGENERATE = 1e-12  # a triangle is degenerate when its area is below this × (its longest edge)²
MAX_TILT = 45.0  # degrees: water tilted more than this from horizontal is worth a warning


def degenerate_triangles(vertices, triangles):
    """(T,) bool: triangles with no area relative to their size (collapsed to a line or a point)."""
    p = np.asarray(vertices, dtype=np.float64)[np.asarray(triangles, dtype=np.int64)]
    area = np.linalg.norm(triangle_area_vectors(np.asarray(vertices, dtype=np.float64), triangles), axis=1)
    edge2 = np.max(np.sum((p - np.roll(p, 1, axis=1)) ** 2, axis=2), axis=1)
    return ~(area > DEGENERATE * edge2)


def water_tilt(space):
    """Angle in degrees between the water's mean normal (water space +z) and world up."""
    return math.degrees(math.acos(min(1.0, abs(float(np.asarray(space.rotation)[2, 2])))))


def frame_warnings(data, beams, reflections=False):
    """Warnings about one frame (``SceneData`` and its ``BeamSet``): why no light enters the
    water when there are no beams, and receivers that lie wholly above the water (unless
    ``reflections``: the light the water reflects is what they get)."""
    warnings = []
    tilt = water_tilt(data.space)
    if tilt > MAX_TILT and not degenerate_triangles(data.water.vertices, data.water.triangles).all():
        warnings.append(f"{data.water.name}: the water is tilted {tilt:.0f}° from horizontal (is it rotated, or "
                        "scaled to zero on an axis?); light is refracted as if its mean plane were level")
    if not len(beams) or not np.any(beams.power > 0.0):
        reason = no_light_reason(data)
        if reason is not None:  # else light enters, and no beam reaches a receiver (or occluders shadow it)
            warnings.append(reason)
    top = float(data.water.vertices[:, 2].max())
    for receiver in () if reflections else data.receivers:
        lowest = float(receiver.positions[..., 2].min())
        if lowest >= top:
            warnings.append(f"{receiver.name}: it lies wholly above the water ({lowest - top:.3g} m above its "
                            "highest point), so no caustic light reaches it")
    return warnings


def no_light_reason(data):
    """Why no light enters the water of ``data`` (a ``SceneData``), naming the object at fault:
    the water, or the light (``data.light_name``); None when light does enter it."""
    water, light = data.water, data.light
    light_name = getattr(data, "light_name", "") or "the light"
    degenerate = degenerate_triangles(water.vertices, water.triangles)
    if degenerate.all():
        return (f"{water.name}: all {len(degenerate)} of its triangles are degenerate (no area: is it scaled to "
                "zero?), so no light enters the water")
    if float(light.strength) <= 0.0:
        return f"{light_name}: its strength is 0, so no light enters the water"
    if float(np.max(light.colour)) <= 0.0:
        return f"{light_name}: its colour is black, so no light enters the water"
    world_up = np.asarray(data.space.rotation, dtype=np.float64)[:, 2]  # world +z in water space
    tilt = water_tilt(data.space)
    if light.kind == "SUN":
        direction = np.asarray(light.direction, dtype=np.float64)
        if direction @ world_up >= 0.0:
            return f"{light_name}: the sun is at or below the water's horizon, so no light enters the water"
        if direction[2] >= 0.0:
            return (f"{water.name}: the water is tilted {tilt:.0f}° from horizontal, so the sun {light_name} is "
                    "at or below its horizon and no light enters it (is it rotated, or scaled to zero on an axis?)")
    else:
        kind = light.kind.lower()
        to_light, irradiance = light.incident(water.vertices)
        above = to_light[:, 2] > 0.0
        if not above.any():
            return f"{light_name}: the {kind} light is at or below the water's surface, so no light enters it"
        if not np.any(irradiance[above] > 0.0):
            return (f"{light_name}: the spot's cone ({math.degrees(float(light.spot_size)):.3g}°) misses the water: "
                    "it points away from it or is too narrow to reach it")
    to_light, _ = light.incident(water.vertices)
    directions, _, _ = refract_into_water(to_light, water.normals, data.ior)
    lit = to_light[:, 2] > 0.0
    if lit.any() and np.all(directions[lit, 2] >= -MIN_DOWNWARD):
        return (f"{light_name}: its light grazes the water, so no refracted ray goes down steeply enough "
                f"(|d.z| < {MIN_DOWNWARD})")
    return None


def unlit_receiver(data, beams, receiver, samples, resolution, integration, reflections=False):
    """Why ``receiver`` (a ``ReceiverMesh`` of ``data``) baked to all zero at ``samples``
    surface points (or texels with surface, ``integration`` exact; None: not rasterised) of a
    ``resolution``² image, ``reflections`` on or off: one warning naming it."""
    prefix = f"{receiver.name}: its bake is all zero:"
    if samples == 0:
        what = "texel centre" if integration == "points" else "texel"
        return (f"{prefix} its UV map covers no {what} at {resolution}×{resolution} (UVs collapsed, "
                "outside 0–1, or islands smaller than a texel)")
    if no_light_reason(data) is not None:
        return f"{prefix} no light enters the water at this frame"
    if float(receiver.positions[..., 2].min()) >= float(data.water.vertices[:, 2].max()):
        if reflections:
            return (f"{prefix} it lies wholly above the water and no light reflected by {data.water.name} reaches "
                    "it (it faces away from the water, lies outside the reflected light, or occluders shadow it)")
        return f"{prefix} it lies wholly above the water"
    return (f"{prefix} no beam refracted by {data.water.name} reaches it (it lies outside the refracted light, "
            "faces away from it, or occluders shadow it)")


def check_beam_range(beams, light_name, strength):
    """Raise ``CausticInputError`` naming the light when a beam's flux (W) or its capped flux
    density C·Φ/a₀ (W/m², its most where it focuses) would not fit float32, the GPU's numbers:
    checked before anything is drawn, so no backend ever sums an infinity."""
    if not len(beams):
        return
    floor = beams.area_floor()
    density = np.divide(beams.power, floor, out=np.zeros_like(beams.power), where=floor > 0.0)
    peak = max(float(beams.power.max()), float(density.max())) * max(float(np.max(beams.colour)), 1.0)
    if not (np.isfinite(peak) and peak <= FLOAT32_MAX):
        raise CausticInputError(f"its light is too strong for float32: a beam's flux density could reach {peak:.3g} "
                                f"W/m² where it focuses (at most {FLOAT32_MAX:.3g}): lower its strength "
                                f"(now {strength:.3g})", light_name)


def float32_peak(image):
    """The largest magnitude in ``image`` (NaN if any value is NaN), without a temporary copy."""
    image = np.asarray(image)
    if not image.size:
        return 0.0
    return max(float(image.max()), -float(image.min()))


def fits_float32(image):
    """True when every value of ``image`` is finite and representable in float32."""
    peak = float32_peak(image)
    return bool(np.isfinite(peak) and peak <= FLOAT32_MAX)


def check_float32_range(image, light_name, strength, where):
    """Raise ``CausticInputError`` naming the light when ``image`` (float64 irradiance, W/m²)
    holds values float32 cannot store (``where``: e.g. "on Floor at frame 3")."""
    peak = float32_peak(image)
    if not (np.isfinite(peak) and peak <= FLOAT32_MAX):
        shown = "beyond any float" if not np.isfinite(peak) else f"{peak:.3g} W/m²"
        raise CausticInputError(f"the irradiance {where} reaches {shown}, more than float32 can store "
                                f"({FLOAT32_MAX:.3g} W/m²): lower the light's strength (now {strength:.3g})",
                                light_name)

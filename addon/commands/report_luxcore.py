"""LuxCoreRender's light tracer beside the extension: a horizontal floor's caustic irradiance.

Optional: ``pyluxcore`` (LuxCoreRender's Python bindings, ``pip install pyluxcore``) is never
required by the extension; ``available()`` says whether it can be imported. The scene given to
LuxCore is the frame's water mesh (its vertex normals as shading normals, a ``glass`` material of
the water's IOR, no reflection) over a white ``matte`` floor, lit by a ``distant`` light: a disc
of half-angle ``SUN_HALF_ANGLE`` (LuxCore's smallest honest sun; a delta light is not offered) of
radiance S/(π·sin²θ), so its irradiance on a plane facing it is S. The engine is ``LIGHTCPU``
(paths start at the light, refract through the water, land on the floor and are connected to the
camera): the method that finds caustics behind specular water.

A pinhole camera under the water looks straight down at the floor's square, so each pixel is a
patch of floor (x right, y up), and a white Lambertian floor shows radiance E/π: E = π·L. Seen from
below the surface, no radiance scaling by η² applies. Units: metres, W/m², water space (z up).
"""

import math
import time

import numpy as np

SUN_HALF_ANGLE = 0.265  # degrees: the sun's disc as seen from Earth
CAMERA_HEIGHT = 0.8  # the camera at this fraction of the way from the floor up to the water's lowest point


def _import_pyluxcore():
    """``pyluxcore``, imported after ``bpy`` where Blender is there: in the other order the two
    bundled sets of libraries abort the process (bpy 5.2.3 with pyluxcore 2.11.2)."""
    try:
        import bpy  # noqa: F401
    except ImportError:
        pass
    import pyluxcore

    return pyluxcore


def available():
    """True when ``pyluxcore`` can be imported."""
    try:
        _import_pyluxcore()
    except ImportError:
        return False
    return True


def _initialised():
    pyluxcore = _import_pyluxcore()
    if not getattr(_initialised, "done", False):
        pyluxcore.Init(lambda message: None)
        _initialised.done = True
    return pyluxcore


def floor_irradiance(vertices, triangles, normals, to_light, strength, ior, floor_z, centre, half,
                     resolution=64, samples=16, colour=(1.0, 1.0, 1.0), water_tint=(1.0, 1.0, 1.0)):
    """Caustic irradiance (resolution, resolution, 3) W/m² on the square floor of side 2·``half``
    around ``centre`` (2,) at height ``floor_z``, row 0 at the lowest y (the bake's UV layout of
    a floor whose UVs follow x and y), and the seconds LuxCore took.

    vertices (V, 3), triangles (T, 3), normals (V, 3): the water; ``to_light`` (3,) unit vector to
    the sun; ``strength`` S W/m²; ``samples``: light-tracer passes per pixel (``batch.haltspp``),
    which sets the noise (∝ 1/√samples) independently of the machine's speed; ``water_tint``: the
    glass's transmission colour (clear by default). The floor beyond the water is lit directly, as
    LuxCore sees it (the extension bakes only the light through the water), where it is not
    shadowed by the water's own edge."""
    pyluxcore = _initialised()
    vertices = np.asarray(vertices, dtype=np.float64)
    scene = pyluxcore.Scene()
    scene.DefineMesh("cv_water", [tuple(v) for v in vertices.tolist()],
                     [tuple(t) for t in np.asarray(triangles, dtype=np.int64).tolist()],
                     [tuple(n) for n in np.asarray(normals, dtype=np.float64).tolist()], None, None, None)
    cx, cy = (float(c) for c in centre)
    # LuxCore's light tracer (2.11.2) splats every path one film row low: film row j shows the floor
    # of row j + 1, and its last row stays empty. Render one more pixel all round (the floor and the
    # view grown to match) and keep film rows 0 … resolution − 1 (= floor rows 1 … resolution) and
    # the inner columns. Left uncorrected this one-row shift was the 50% plateau on waves whose
    # caustics vary along y (tests/test_report_luxcore.py pins the row at the water's edge).
    film = int(resolution) + 2
    half = float(half) * film / int(resolution)
    corners = [(cx - half, cy - half, floor_z), (cx + half, cy - half, floor_z),
               (cx + half, cy + half, floor_z), (cx - half, cy + half, floor_z)]
    scene.DefineMesh("cv_floor", corners, [(0, 1, 2), (0, 2, 3)], None, None, None, None)
    theta = math.radians(SUN_HALF_ANGLE)
    gain = float(strength) / (math.pi * math.sin(theta) ** 2)
    camera_z = float(floor_z) + CAMERA_HEIGHT * (float(vertices[:, 2].min()) - floor_z)
    d = [-float(c) for c in np.asarray(to_light, dtype=np.float64)]  # plain floats: repr() is parsed
    floor_z, half, camera_z = float(floor_z), float(half), float(camera_z)
    fov = math.degrees(2.0 * math.atan(half / (camera_z - floor_z)))
    r, g, b = (float(c) for c in colour)
    tint = " ".join(repr(float(c)) for c in water_tint)
    props = pyluxcore.Properties()
    props.SetFromString(f"""
scene.materials.cv_water.type = glass
scene.materials.cv_water.kr = 0 0 0
scene.materials.cv_water.kt = {tint}
scene.materials.cv_water.interiorior = {float(ior)!r}
scene.materials.cv_water.exteriorior = 1.0
scene.materials.cv_floor.type = matte
scene.materials.cv_floor.kd = 1 1 1
scene.objects.cv_water.shape = cv_water
scene.objects.cv_water.material = cv_water
scene.objects.cv_floor.shape = cv_floor
scene.objects.cv_floor.material = cv_floor
scene.lights.cv_sun.type = distant
scene.lights.cv_sun.direction = {d[0]!r} {d[1]!r} {d[2]!r}
scene.lights.cv_sun.theta = {SUN_HALF_ANGLE!r}
scene.lights.cv_sun.color = {r!r} {g!r} {b!r}
scene.lights.cv_sun.gain = {gain!r} {gain!r} {gain!r}
scene.camera.type = perspective
scene.camera.lookat.orig = {cx!r} {cy!r} {camera_z!r}
scene.camera.lookat.target = {cx!r} {cy!r} {floor_z!r}
scene.camera.up = 0 1 0
scene.camera.fieldofview = {fov!r}
""")
    scene.Parse(props)
    config = pyluxcore.Properties()
    config.SetFromString(f"""
renderengine.type = LIGHTCPU
sampler.type = RANDOM
film.width = {film}
film.height = {film}
film.filter.type = NONE
film.outputs.0.type = RGB
film.outputs.0.filename = cv_unused.exr
light.maxdepth = 8
batch.haltspp = {int(samples)}
batch.halttime = 0
""")
    session = pyluxcore.RenderSession(pyluxcore.RenderConfig(config, scene))
    start = time.perf_counter()
    session.Start()
    try:
        while not session.HasDone():
            time.sleep(0.05)
            session.UpdateStats()
        seconds = time.perf_counter() - start
        radiance = np.zeros((film, film, 3), dtype=np.float32)
        session.GetFilm().GetOutputFloat(pyluxcore.FilmOutputType.RGB, radiance)
    finally:
        session.Stop()
    return math.pi * radiance[:-2, 1:-1].astype(np.float64), seconds  # row 0: the lowest y


def error_curve(reference, samples_list, **scene):
    """[(samples, seconds, rel-L1 against ``reference``)] for each light-tracer sample count:
    LuxCore's error against its run time, the curve the report draws beside the extension's."""
    reference = np.asarray(reference, dtype=np.float64)
    points = []
    for samples in samples_list:
        image, seconds = floor_irradiance(samples=samples, **scene)
        points.append((int(samples), seconds, float(np.abs(image - reference).sum() / reference.sum())))
    return points

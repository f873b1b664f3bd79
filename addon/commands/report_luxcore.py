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
    """True when ``pyluxcore`` is installed, found without importing it: its bundled libraries,
    once loaded, make Mesa's llvmpipe abort on a later draw in the same process (a GPU test after
    the test collection imported it, bpy 5.2.3 with pyluxcore 2.11.2). A broken install then fails
    when LuxCore runs, and the report ends its curve with the reason."""
    import importlib.util

    try:
        return importlib.util.find_spec("pyluxcore") is not None
    except (ImportError, ValueError):
        return False


def _quiet(message):
    """LuxCore's log lines: dropped."""


def _initialised():
    pyluxcore = _import_pyluxcore()
    if not getattr(_initialised, "done", False):
        pyluxcore.Init(_quiet)
        pyluxcore.SetLogHandler(None)
        _initialised.done = True
    return pyluxcore


def _mesh_lines(name, material):
    return f"""
scene.objects.{name}.shape = {name}
scene.objects.{name}.material = {material}
"""


def _run(scene, props, film_w, film_h, samples=None, seconds=None, threads=1):
    """Parse ``props`` into ``scene``, run LIGHTCPU until ``samples`` passes (``batch.haltspp``) or
    ``seconds`` (``batch.halttime``); returns (radiance (film_h, film_w, 3), seconds taken)."""
    pyluxcore = _import_pyluxcore()
    scene.Parse(props)
    halt = f"batch.haltspp = {int(samples)}\nbatch.halttime = 0" if samples else \
        f"batch.haltspp = 0\nbatch.halttime = {float(seconds)!r}"
    config = pyluxcore.Properties()
    config.SetFromString(f"""
renderengine.type = LIGHTCPU
sampler.type = RANDOM
native.threads.count = {int(threads)}
film.width = {int(film_w)}
film.height = {int(film_h)}
film.filter.type = NONE
film.outputs.0.type = RGB
film.outputs.0.filename = cv_unused.exr
light.maxdepth = 8
{halt}
""")
    session = pyluxcore.RenderSession(pyluxcore.RenderConfig(config, scene))
    start = time.perf_counter()
    pyluxcore.SetLogHandler(_quiet)
    session.Start()
    try:
        while not session.HasDone():
            time.sleep(0.02)
            session.UpdateStats()
        taken = time.perf_counter() - start
        radiance = np.zeros((int(film_h), int(film_w), 3), dtype=np.float32)
        session.GetFilm().GetOutputFloat(pyluxcore.FilmOutputType.RGB, radiance)
    finally:
        session.Stop()
        # no Python log handler left behind: LuxCore logs while the process exits, and a Python
        # callback then crashes it (exit code −11 after a finished report, pyluxcore 2.11.2)
        pyluxcore.SetLogHandler(None)
    return radiance.astype(np.float64), taken


def _scene_text(vertices, to_light, strength, ior, colour, water_tint):
    theta = math.radians(SUN_HALF_ANGLE)
    gain = float(strength) / (math.pi * math.sin(theta) ** 2)
    d = [-float(c) for c in np.asarray(to_light, dtype=np.float64)]  # plain floats: repr() is parsed
    r, g, b = (float(c) for c in colour)
    tint = " ".join(repr(float(c)) for c in water_tint)
    return f"""
scene.materials.cv_water.type = glass
scene.materials.cv_water.kr = 0 0 0
scene.materials.cv_water.kt = {tint}
scene.materials.cv_water.interiorior = {float(ior)!r}
scene.materials.cv_water.exteriorior = 1.0
scene.materials.cv_white.type = matte
scene.materials.cv_white.kd = 1 1 1
scene.materials.cv_black.type = matte
scene.materials.cv_black.kd = 0 0 0
scene.objects.cv_water.shape = cv_water
scene.objects.cv_water.material = cv_water
scene.lights.cv_sun.type = distant
scene.lights.cv_sun.direction = {d[0]!r} {d[1]!r} {d[2]!r}
scene.lights.cv_sun.theta = {SUN_HALF_ANGLE!r}
scene.lights.cv_sun.color = {r!r} {g!r} {b!r}
scene.lights.cv_sun.gain = {gain!r} {gain!r} {gain!r}
"""


def _camera_text(origin, target, up, fov, hither):
    o, t, u = ([float(c) for c in v] for v in (origin, target, up))
    return f"""
scene.camera.type = perspective
scene.camera.lookat.orig = {o[0]!r} {o[1]!r} {o[2]!r}
scene.camera.lookat.target = {t[0]!r} {t[1]!r} {t[2]!r}
scene.camera.up = {u[0]!r} {u[1]!r} {u[2]!r}
scene.camera.fieldofview = {float(fov)!r}
scene.camera.cliphither = {float(hither)!r}
scene.camera.clipyon = 1e30
"""


def _new_scene(vertices, triangles, normals):
    pyluxcore = _initialised()
    scene = pyluxcore.Scene()
    scene.DefineMesh("cv_water", [tuple(v) for v in np.asarray(vertices, dtype=np.float64).tolist()],
                     [tuple(t) for t in np.asarray(triangles, dtype=np.int64).tolist()],
                     [tuple(n) for n in np.asarray(normals, dtype=np.float64).tolist()], None, None, None)
    return scene


def floor_irradiance(vertices, triangles, normals, to_light, strength, ior, floor_z, centre, half,
                     resolution=64, samples=16, colour=(1.0, 1.0, 1.0), water_tint=(1.0, 1.0, 1.0), seconds=None):
    """Caustic irradiance (resolution, resolution, 3) W/m² on the square floor of side 2·``half``
    around ``centre`` (2,) at height ``floor_z``, row 0 at the lowest y (the bake's UV layout of
    a floor whose UVs follow x and y), and the seconds LuxCore took.

    vertices (V, 3), triangles (T, 3), normals (V, 3): the water; ``to_light`` (3,) unit vector to
    the sun; ``strength`` S W/m²; ``samples``: light-tracer passes per pixel (``batch.haltspp``),
    which sets the noise (∝ 1/√samples) independently of the machine's speed (``seconds``: a halt
    time instead); ``water_tint``: the glass's transmission colour (clear by default). The floor
    beyond the water is lit directly, as LuxCore sees it (the extension bakes only the light
    through the water), where it is not shadowed by the water's own edge."""
    vertices = np.asarray(vertices, dtype=np.float64)
    scene = _new_scene(vertices, triangles, normals)
    cx, cy = (float(c) for c in centre)
    # LuxCore's light tracer (2.11.2) splats every path one film row low: film row j shows the floor
    # of row j + 1, and its last row stays empty (measured looking down, whatever the up vector,
    # and looking sideways with up = −z: planar_layout keeps to those cases).
    # Render one more pixel all round (the floor and the view grown to match) and keep film rows
    # 0 … resolution − 1 (= floor rows 1 … resolution) and the inner columns. Left uncorrected, this
    # one-row shift was the 50% plateau on waves whose caustics vary along y
    # (tests/test_report_luxcore.py pins the row at the water's edge).
    film = int(resolution) + 2
    half = float(half) * film / int(resolution)
    floor_z = float(floor_z)
    corners = [(cx - half, cy - half, floor_z), (cx + half, cy - half, floor_z),
               (cx + half, cy + half, floor_z), (cx - half, cy + half, floor_z)]
    scene.DefineMesh("cv_floor", corners, [(0, 1, 2), (0, 2, 3)], None, None, None, None)
    camera_z = floor_z + CAMERA_HEIGHT * (float(vertices[:, 2].min()) - floor_z)
    fov = math.degrees(2.0 * math.atan(half / (camera_z - floor_z)))
    pyluxcore = _import_pyluxcore()
    props = pyluxcore.Properties()
    props.SetFromString(_scene_text(vertices, to_light, strength, ior, colour, water_tint)
                        + _mesh_lines("cv_floor", "cv_white")
                        + _camera_text((cx, cy, camera_z), (cx, cy, floor_z), (0, 1, 0), fov, 1e-3))
    radiance, taken = _run(scene, props, film, film, samples=samples, seconds=seconds)
    return math.pi * radiance[:-2, 1:-1], taken  # row 0: the lowest y


PLANAR_TOLERANCE = 1e-4  # of the receiver's size: how far from one plane (and one affine UV map) it may be
OVERSAMPLE = 2  # film pixels per texel side (the shorter side), binned into texels by their centres
CAMERA_DEPTH = 0.8  # the camera at most this fraction of the way from the receiver to the water


def planar_layout(receiver, resolution, z_water):
    """How LuxCore films ``receiver`` (a ``ReceiverMesh``, water space) into its UV layout of
    ``resolution``² texels: a dict with the plane (origin, ``normal`` on the front side), the
    camera's ``up`` and ``right`` axes, the affine map ``to_uv`` (4, 2) from [point, 1] to uv, and
    the submerged texels' rectangle (``centre``, ``texels`` along u and v, a texel's ``sides`` m). Raises ``ValueError``
    with the reason for a receiver it cannot film: not planar, a UV map that is not affine, no
    texel below ``z_water`` (the water's lowest point)."""
    from ..core.receivers.uv_raster import rasterize_uv

    corners = np.asarray(receiver.positions, dtype=np.float64).reshape(-1, 3)
    uv = np.asarray(receiver.uv, dtype=np.float64).reshape(-1, 2)
    tri = corners.reshape(-1, 3, 3)
    faces = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal = faces.sum(axis=0)
    size = float(np.ptp(corners, axis=0).max()) if len(corners) else 0.0
    length = float(np.linalg.norm(normal))
    if size <= 0.0 or not length > 0.0:
        raise ValueError("it is not planar (LuxCore is filmed by one camera per flat receiver)")
    normal /= length
    if float(np.sum(np.asarray(receiver.normals, dtype=np.float64).reshape(-1, 3) @ normal)) < 0.0:
        normal = -normal
    origin = corners.mean(axis=0)
    if float(np.abs((corners - origin) @ normal).max()) > PLANAR_TOLERANCE * size:
        raise ValueError("it is not planar (LuxCore is filmed by one camera per flat receiver)")
    design = np.column_stack([corners, np.ones(len(corners))])
    to_uv, *_ = np.linalg.lstsq(design, uv, rcond=None)
    if float(np.abs(design @ to_uv - uv).max()) > PLANAR_TOLERANCE:
        raise ValueError("its UV map is not one affine map of its plane")
    from_uv, *_ = np.linalg.lstsq(np.column_stack([uv, np.ones(len(uv))]), corners, rcond=None)
    up = from_uv[1] - normal * float(from_uv[1] @ normal)  # along +v
    along_u = from_uv[0] - normal * float(from_uv[0] @ normal)
    if float(np.linalg.norm(up)) <= 1e-12 or float(np.linalg.norm(along_u)) <= 1e-12:
        raise ValueError("its UV map has no extent along u or v")
    if abs(float(up @ along_u)) > PLANAR_TOLERANCE * float(np.linalg.norm(up) * np.linalg.norm(along_u)):
        raise ValueError("its UV axes are not at right angles on it (a pixel grid cannot follow its texels)")
    up /= np.linalg.norm(up)
    if up[2] > 1e-6:  # walls filmed with up = −z: the raw film's one-row shift was measured there
        up = -up  # (and looking down); up = +z gave the same texels within noise, its film unmeasured
    right = np.cross(-normal, up)  # LuxCore's image x: view direction × up
    samples = rasterize_uv(receiver.uv, receiver.positions, receiver.normals, resolution, resolution)
    under = samples.positions[:, 2] < z_water
    if not under.any():
        raise ValueError("no texel of it lies below the water")
    size = int(resolution)
    iu, iv = samples.texel[under] % size, samples.texel[under] // size
    u0, u1, v0, v1 = iu.min() / size, (iu.max() + 1) / size, iv.min() / size, (iv.max() + 1) / size
    centre = np.array([0.5 * (u0 + u1), 0.5 * (v0 + v1), 1.0]) @ from_uv
    sides = np.linalg.norm(np.stack([along_u, up * np.linalg.norm(from_uv[1])]), axis=1) / size  # m a texel
    return {"normal": normal, "up": up, "right": right, "to_uv": to_uv, "centre": centre,
            "texels": (int(iu.max() - iu.min() + 1), int(iv.max() - iv.min() + 1)), "sides": sides}


def pixel_grid(side_u, side_v, texels):
    """Square pixels m_u × m_v a texel of sides ``side_u`` × ``side_v`` m: at least ``OVERSAMPLE``
    along the shorter side, the fewest whose sizes agree so closely that over ``texels`` texels the
    two grids drift apart by under a tenth of a pixel. Raises ``ValueError`` when none does (up to
    64 pixels a texel side)."""
    ratio = side_u / side_v
    for m_short in range(OVERSAMPLE, 65):
        if ratio >= 1.0:
            m_u, m_v = max(1, round(m_short * ratio)), m_short
        else:
            m_u, m_v = m_short, max(1, round(m_short / ratio))
        drift = abs(side_u / m_u - side_v / m_v) / (side_v / m_v) * texels * max(m_u, m_v)
        if drift < 0.1 and max(m_u, m_v) <= 64:
            return m_u, m_v
    raise ValueError(f"its texels' sides ({side_u:.4g} × {side_v:.4g} m) admit no square pixel grid")


def receiver_irradiance(water, receivers, occluders, light, ior, target, resolution, samples=None, seconds=None,
                        threads=1):
    """LuxCore's light tracer on the frame's scene, filmed onto ``receivers[target]``: its caustic
    irradiance (resolution², 3) W/m² in the bake's UV layout (row 0 is v = 0; texels it does not
    film are 0) and the seconds it took. ``water``: (vertices, triangles, normals) (the normals the
    bake uses); ``receivers``/``occluders``: ``ReceiverMesh``/``OccluderMesh`` lists; ``light``:
    a sun (``Light``); the target receiver is white matte, every other receiver and occluder black
    (no interreflection, as in the extension). A perspective camera under the water faces the
    receiver's submerged part from along its normal, its near clipping plane just before the
    receiver's plane, so nothing in between hides it; its film, ``OVERSAMPLE`` pixels a texel
    side, is binned into texels by each pixel's centre (mapped to uv by the receiver's own affine
    UV map: ``planar_layout``)."""
    vertices, triangles, normals = (np.asarray(a) for a in water)
    z_water = float(np.asarray(vertices)[:, 2].min())
    layout = planar_layout(receivers[target], resolution, z_water)
    scene = _new_scene(vertices, triangles, normals)
    lines = []
    for k, receiver in enumerate(receivers):
        corners = np.asarray(receiver.positions, dtype=np.float64).reshape(-1, 3)
        faces = np.arange(len(corners)).reshape(-1, 3)
        scene.DefineMesh(f"cv_r{k}", [tuple(v) for v in corners.tolist()], [tuple(f) for f in faces.tolist()],
                         None, None, None, None)
        lines.append(_mesh_lines(f"cv_r{k}", "cv_white" if k == target else "cv_black"))
    for k, occluder in enumerate(occluders):
        scene.DefineMesh(f"cv_o{k}", [tuple(v) for v in np.asarray(occluder.vertices, dtype=np.float64).tolist()],
                         [tuple(t) for t in np.asarray(occluder.triangles, dtype=np.int64).tolist()],
                         None, None, None, None)
        lines.append(_mesh_lines(f"cv_o{k}", "cv_black"))
    # the film: square pixels (LuxCore's light tracer films nothing with a screenwindow that would
    # stretch them), m_u × m_v a texel (pixel_grid), over the submerged texels' rectangle, with
    # pixel edges on texel edges (each texel the mean of whole pixels) and one more pixel all round
    # (the row shift below)
    (n_u, n_v), (side_u, side_v) = layout["texels"], layout["sides"]
    m_u, m_v = pixel_grid(side_u, side_v, max(n_u, n_v))
    width, height = n_u * m_u + 2, n_v * m_v + 2
    pixel = side_v / m_v
    normal, centre = layout["normal"], layout["centre"]
    reach = 0.5 * max(width, height) * pixel
    if normal[2] > 1e-3:
        reach = min(reach, CAMERA_DEPTH * (z_water - centre[2]) / normal[2])
    if not reach > 0.0:
        raise ValueError(f"{receivers[target].name}: no room for a camera between it and the water")
    camera = centre + normal * reach
    # LuxCore's fieldofview spans the film's longer side (measured: taken as the shorter, a wall's
    # 322 × 119 film showed its plate's shadow 2.7× too tall)
    fov = math.degrees(2.0 * math.atan(0.5 * max(width, height) * pixel / reach))
    pyluxcore = _import_pyluxcore()
    props = pyluxcore.Properties()
    props.SetFromString(_scene_text(vertices, -np.asarray(light.direction, dtype=np.float64),
                                    float(light.strength) * float(np.mean(light.colour)), ior,
                                    (1.0, 1.0, 1.0), (1.0, 1.0, 1.0))
                        + "".join(lines) + _camera_text(camera, centre, layout["up"], fov, 0.999 * reach))
    radiance, taken = _run(scene, props, width, height, samples=samples, seconds=seconds, threads=threads)
    # pixel (row j, column i) shows screen row j + 1 from the bottom (LuxCore's one-row shift)
    j, i = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    a = (i + 0.5 - 0.5 * width) * pixel
    b = (j + 1.5 - 0.5 * height) * pixel
    points = centre + a[..., None] * layout["right"] + b[..., None] * layout["up"]
    uv = np.column_stack([points.reshape(-1, 3), np.ones(points[..., 0].size)]) @ layout["to_uv"]
    texel_u, texel_v = np.floor(uv[:, 0] * resolution), np.floor(uv[:, 1] * resolution)
    inside = (texel_u >= 0) & (texel_u < resolution) & (texel_v >= 0) & (texel_v < resolution)
    inside &= ((i > 0) & (i < width - 1) & (j < height - 2)).ravel()  # not the margin (screen rows 1 … H − 2)
    index = (texel_v[inside] * resolution + texel_u[inside]).astype(np.int64)
    count = np.bincount(index, minlength=resolution * resolution).astype(np.float64)
    image = np.zeros((resolution * resolution, 3))
    for c in range(3):
        total = np.bincount(index, weights=radiance.reshape(-1, 3)[inside, c], minlength=resolution * resolution)
        image[:, c] = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
    return math.pi * image.reshape(resolution, resolution, 3), taken


def error_curve(reference, samples_list, **scene):
    """[(samples, seconds, rel-L1 against ``reference``)] for each light-tracer sample count:
    LuxCore's error against its run time, the curve the report draws beside the extension's."""
    reference = np.asarray(reference, dtype=np.float64)
    points = []
    for samples in samples_list:
        image, seconds = floor_irradiance(samples=samples, **scene)
        points.append((int(samples), seconds, float(np.abs(image - reference).sum() / reference.sum())))
    return points

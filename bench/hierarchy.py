"""Benchmark: hierarchical against flat culling and clamping (the paper's §4.1, Table 1).

    .venv/bin/python bench/hierarchy.py [--sizes 120 160 200 500 1000] [--repeats 3]

The demo pool (4 m × 4 m, 1.5 m deep; floor, four walls, a sphere and a box as receivers'
bounding boxes, sun 30° from vertical) with wavy grid water meshes of each size, seen from
four cameras whose frusta hold ≈ 100%, 50%, 35% and 25% of the beams (the paper's views).
For each: culling+clamping time of the flat and hierarchical modes (best of ``repeats``),
their ratio, the visible fraction, and per mesh the hierarchy's update cost per frame and a
whole frame on the CPU core (beams from the mesh + bounding points + update + cull).
No Blender needed. ``main(argv)`` is the entry point for bench/run.py.
"""

import argparse
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _path in (REPO, os.path.join(REPO, "tests")):
    if _path not in sys.path:
        sys.path.insert(0, _path)

import numpy as np  # noqa: E402

from addon.core.light.beams import build_beams  # noqa: E402
from addon.core.light.hierarchy import BeamHierarchy, frustum_planes, look_at_matrix, perspective_matrix  # noqa: E402
from addon.core.light.lights import Light  # noqa: E402
from addon.core.mesh import vertex_normals  # noqa: E402
from reference.height_fields import WaveField, grid_mesh  # noqa: E402

POOL_HALF, POOL_DEPTH, WALL_TOP = 2.0, 1.5, 0.3  # m, as examples/pool_scene.py
EXTENT = (-POOL_HALF, POOL_HALF, -POOL_HALF, POOL_HALF)
# The demo's sun: rotation (30°, 0°, 20°), so it stands 30° from vertical toward azimuth −70°.
TO_LIGHT = np.array([np.sin(np.radians(30)) * np.cos(np.radians(-70)),
                     np.sin(np.radians(30)) * np.sin(np.radians(-70)), np.cos(np.radians(30))])
IOR = 1.333
ASPECT = 16.0 / 9.0
NEAR, FAR = 0.1, 100.0

# Views (eye, target) in water space; the vertical field of view is searched per view so
# that the frustum holds the wanted fraction of the beams (the paper's 100/50/35/25%).
VIEWS = (
    ("100%", 1.00, (0.0, -6.5, 4.0), (0.0, 0.0, -0.75)),
    ("50%", 0.50, (-3.5, -4.0, 2.0), (-0.6, -0.4, -1.2)),
    ("35%", 0.35, (3.0, -4.5, 3.2), (0.6, 0.2, -1.4)),
    ("25%", 0.25, (1.0, -1.2, 2.5), (1.0, 1.0, -1.5)),
)


def wave_field(time_s=0.0):
    """Three travelling waves, 1.5–3 cm high, 0.6–1.6 m long (slopes up to ≈ 0.3)."""
    k = np.array([[4.8, 1.5], [-2.0, 4.0], [7.0, -6.0]])
    omega = np.sqrt(9.81 * np.linalg.norm(k, axis=1))  # deep-water dispersion
    return WaveField([0.03, 0.02, 0.015], k[:, 0], k[:, 1], np.array([0.0, 1.0, 2.0]) - omega * time_s)


def sun_light():
    return Light("SUN", np.ones(3), 3.0, direction=-TO_LIGHT)


def pool_mesh(n, time_s=0.0):
    """(vertices, triangles) of an n×n wavy water grid over the pool."""
    return grid_mesh(wave_field(time_s), EXTENT, n)


def pool_beams(vertices, triangles):
    return build_beams(vertices, triangles, vertex_normals(vertices, triangles), sun_light(), IOR)


def demo_boxes():
    """(7, 2, 3) receivers' bounding boxes of the demo pool in water space (m)."""
    h, d, w = POOL_HALF, POOL_DEPTH, WALL_TOP
    cube_half = 0.3 * (abs(np.cos(0.5)) + abs(np.sin(0.5)))  # the 0.6 m cube turned 0.5 rad
    return np.array([
        [[-h, -h, -d], [h, h, -d]],  # floor
        [[-h, -h, -d], [-h, h, w]], [[h, -h, -d], [h, h, w]],  # walls west, east
        [[-h, -h, -d], [h, -h, w]], [[-h, h, -d], [h, h, w]],  # walls south, north
        [[-1.0, 0.0, -1.4], [-0.2, 0.8, -0.6]],  # sphere r 0.4 at (−0.6, 0.4, −1.0)
        [[0.8 - cube_half, -0.6 - cube_half, -1.5], [0.8 + cube_half, -0.6 + cube_half, -0.9]],  # cube
    ])


def view_matrix(eye, target, fov_y):
    """Water-local → clip matrix of a perspective camera (OpenGL convention)."""
    return perspective_matrix(fov_y, ASPECT, NEAR, FAR) @ look_at_matrix(eye, target)


def visible_fraction(hierarchy, planes, boxes):
    """Fraction of the beams inside the frustum (before receivers' boxes drop any)."""
    stats = hierarchy.cull_and_clamp(planes, boxes, hierarchical=False).stats
    return stats["visible"] / max(stats["beams"], 1)


def fit_view(hierarchy, boxes, eye, target, fraction, steps=30):
    """(planes, fov_y, achieved fraction): the narrowest vertical field of view (degrees)
    whose frustum holds at least ``fraction`` of the beams (bisection; the fraction grows
    with the field of view because the frusta are nested)."""
    lo, hi = 1.0, 170.0
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if visible_fraction(hierarchy, frustum_planes(view_matrix(eye, target, mid)), boxes) >= fraction:
            hi = mid
        else:
            lo = mid
    planes = frustum_planes(view_matrix(eye, target, hi))
    return planes, hi, visible_fraction(hierarchy, planes, boxes)


def paper_views(hierarchy, boxes):
    """[(name, planes, fov_y, fraction)] for the four views, fitted on ``hierarchy``'s frame.

    The 100% view gets 10% more field of view than the narrowest that holds every beam, so
    that, like a real camera framing the whole pool, its edges do not graze the beams."""
    out = []
    for name, fraction, eye, target in VIEWS:
        planes, fov, got = fit_view(hierarchy, boxes, eye, target, min(fraction, 0.99999))
        if fraction >= 1.0:
            fov *= 1.1
            planes = frustum_planes(view_matrix(eye, target, fov))
            got = visible_fraction(hierarchy, planes, boxes)
        out.append((name, planes, fov, got))
    return out


def best_of(repeats, fn):
    best, result = np.inf, None
    for _ in range(repeats):
        started = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - started)
    return best, result


def same_result(a, b):
    a, b = a.sorted(), b.sorted()
    return (np.array_equal(a.rows, b.rows) and np.array_equal(a.z_lo, b.z_lo)
            and np.array_equal(a.z_hi, b.z_hi))


def bench(sizes=(120, 160, 200, 500, 1000), repeats=3, out=print):
    boxes = demo_boxes()
    z_bottom = float(boxes[:, 0, 2].min())
    views = None
    out("Culling + clamping: flat (per beam) against hierarchical (parent beams), demo pool, 7 receiver boxes")
    out(f"times in ms, best of {repeats}; 'same' = identical beams and spans in both modes")
    header = (f"{'water':>6} {'beams':>8} {'view':>5} {'visible':>7} {'kept':>8} {'flat':>9} {'hier.':>8} "
              f"{'ratio':>6} {'same':>5} {'nodes':>6} {'leaves':>6} {'beam tests':>10}")
    rows = []
    summary = []
    for n in sizes:
        repeats_n = repeats if n <= 500 else max(1, repeats - 1)
        t0 = time.perf_counter()
        vertices, triangles = pool_mesh(n, 0.0)
        beams0 = pool_beams(vertices, triangles)
        t_beams = time.perf_counter() - t0
        t0 = time.perf_counter()
        hierarchy = BeamHierarchy.build(vertices, triangles)
        t_build = time.perf_counter() - t0
        hierarchy.update(beams0, z_bottom)
        cold = dict(hierarchy.timing)  # first frame: leaves sorted
        vertices1, _ = pool_mesh(n, 1.0 / 24.0)  # the next frame: the waves moved
        beams1 = pool_beams(vertices1, triangles)
        warm = {}
        for _ in range(repeats_n):  # the next frame's update, best of the repeats per part
            hierarchy.update(beams1, z_bottom)
            warm = {k: min(v, warm.get(k, np.inf)) for k, v in hierarchy.timing.items()}
        if views is None:
            views = paper_views(hierarchy, boxes)
        for name, planes, _, _ in views:
            def cull(hierarchical, tree=hierarchy, frustum=planes):
                return tree.cull_and_clamp(frustum, boxes, hierarchical=hierarchical)

            t_flat, flat = best_of(repeats_n, lambda: cull(False))
            t_hier, hier = best_of(repeats_n, lambda: cull(True))
            s = hier.stats
            fraction = flat.stats["visible"] / max(len(beams1), 1)
            line = (f"{n:>5}² {len(beams1):>8} {name:>5} {100 * fraction:>6.1f}% {len(flat.rows):>8} "
                    f"{1e3 * t_flat:>9.2f} {1e3 * t_hier:>8.2f} {t_flat / t_hier:>5.1f}× "
                    f"{'yes' if same_result(flat, hier) else 'NO':>5} {s['node_tests']:>6} {s['leaves_tested']:>6} "
                    f"{s['beam_plane_tests'] + s['beam_box_tests']:>10}")
            rows.append(line)
            summary.append((n, name, t_flat, t_hier, warm, t_beams))
        rows.append(
            f"{'':>6} preprocess {1e3 * t_build:.1f} ms (depth {hierarchy.depth}, {hierarchy.buckets[0]}×"
            f"{hierarchy.buckets[1]} buckets, {len(beams1) / hierarchy.leaf_count:.1f} beams/leaf); per frame: "
            f"bounding points {1e3 * warm['beams']:.1f} ms (both modes), hierarchy update "
            f"{1e3 * warm['nodes']:.1f} ms ({1e3 * cold['nodes']:.1f} ms when the beam set changes); "
            f"beams from the mesh {1e3 * t_beams:.0f} ms")
    out(header)
    for line in rows:
        out(line)
    out("\nWhole frame on the CPU core (beams from the mesh + bounding points [+ update] + cull/clamp), ms:")
    out(f"{'water':>6} {'view':>5} {'flat':>9} {'hier.':>9} {'ratio':>6}   cull+clamp+update only: "
        f"{'flat':>8} {'hier.':>8} {'ratio':>6}")
    for n, name, t_flat, t_hier, warm, t_beams in summary:
        f_frame = t_beams + warm["beams"] + t_flat
        h_frame = t_beams + warm["beams"] + warm["nodes"] + t_hier
        f_core = warm["beams"] + t_flat
        h_core = warm["beams"] + warm["nodes"] + t_hier
        out(f"{n:>5}² {name:>5} {1e3 * f_frame:>9.1f} {1e3 * h_frame:>9.1f} {f_frame / h_frame:>5.2f}×   "
            f"{'':>22} {1e3 * f_core:>8.1f} {1e3 * h_core:>8.1f} {f_core / h_core:>5.2f}×")
    return summary


def main(argv=None):
    parser = argparse.ArgumentParser(prog="bench/hierarchy.py", description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[120, 160, 200, 500, 1000])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    started = time.perf_counter()
    bench(tuple(args.sizes), args.repeats)
    print(f"\n(benchmark ran {time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main(sys.argv[1:])

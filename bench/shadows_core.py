"""Benchmark: the numpy core of shadowed caustics (ray casting, visibility, shadow map, culling).

    .venv/bin/python bench/shadows_core.py [--rays 1000000] [--sizes 120 160 200] [--repeats 3]

1. Ray casting (addon/core/occlusion/raycast.py): build time, depth, rays/s of first_hit and any_hit
   for ``--rays`` rays against 10⁴ and 10⁵ triangles, in two scenes: *pool* (a tessellated
   sphere over a tessellated floor, rays from the water plane going down within ±17° of
   vertical, most of them hitting) and *soup* (random small triangles in a 2 m cube, rays in
   random directions from a 6 m cube, most missing); box and triangle tests per ray.
2. The demo pool (examples/pool_scene.py: 4 m × 4 m, 1.5 m deep, sun 30° from vertical, the
   diving board above the water; bench/hierarchy.py's waves) for each water size: the per-
   vertex visibility (rays cast, time) against the board, a 5120-triangle ball in its place and
   the board moved aside (the skip test casts nothing), the skip test alone; the underwater
   shadow map (floor, four walls, sphere 48×24, box) built at 1 cm and at the 512² bake texel,
   and 10⁶ lookups; the per-corner alternative
   (``refracted_reach``); hierarchical shadow culling counts for S_min 0.5 / 0.65 / 0.8 / 1.0.
Times are best of ``--repeats``; compare them only as ratios within one run.
No Blender needed. ``main(argv)`` is the entry point.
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
from addon.core.light.hierarchy import BeamHierarchy  # noqa: E402
from addon.core.mesh import vertex_normals  # noqa: E402
from addon.core.occlusion import shadows  # noqa: E402
from addon.core.occlusion.raycast import TriangleBVH  # noqa: E402
from addon.core.scene_data import OccluderMesh, WaterMesh  # noqa: E402
from bench.hierarchy import IOR, POOL_DEPTH, POOL_HALF, WALL_TOP, best_of, pool_mesh, sun_light  # noqa: E402


def uv_sphere(centre, radius, segments, rings):
    """Triangles (2·segments·rings, 3, 3) of a UV sphere (the poles as degenerate quads' halves)."""
    theta = np.linspace(0.0, np.pi, rings + 1)
    phi = np.linspace(0.0, 2 * np.pi, segments + 1)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    v = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1) * radius + centre
    a, b, c, d = v[:-1, :-1], v[1:, :-1], v[1:, 1:], v[:-1, 1:]
    return np.concatenate([np.stack([a, b, c], -2).reshape(-1, 3, 3), np.stack([a, c, d], -2).reshape(-1, 3, 3)])


def grid_quads(corner, u, v, n):
    """Triangles (2n², 3, 3) tiling the parallelogram corner + s·u + r·v, s, r ∈ [0, 1]."""
    s = np.linspace(0.0, 1.0, n + 1)
    gs, gr = np.meshgrid(s, s)
    p = corner + gs[..., None] * u + gr[..., None] * v
    a, b, c, d = p[:-1, :-1], p[:-1, 1:], p[1:, 1:], p[1:, :-1]
    return np.concatenate([np.stack([a, b, c], -2).reshape(-1, 3, 3), np.stack([a, c, d], -2).reshape(-1, 3, 3)])


def box_triangles(lo, hi, rotation_z=0.0, centre=None):
    """The 12 triangles of a box (lo, hi), turned by ``rotation_z`` (rad) about its centre."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    faces = np.array([[0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5]])
    if rotation_z:
        mid = 0.5 * (lo + hi) if centre is None else np.asarray(centre, float)
        cs, sn = np.cos(rotation_z), np.sin(rotation_z)
        rot = np.array([[cs, -sn, 0.0], [sn, cs, 0.0], [0.0, 0.0, 1.0]])
        c = (c - mid) @ rot.T + mid
    return c[faces]


# ------------------------------------------------------------------------------ 1. ray casting
def pool_scene(triangles, rng, rays):
    sphere_n = max(4, int(np.sqrt(triangles / 4)))
    sphere = uv_sphere(np.array([0.0, 0.0, -1.0]), 0.5, 2 * sphere_n, sphere_n)
    floor_n = max(1, int(np.sqrt(max(triangles - len(sphere), 2) / 2)))
    floor = grid_quads(np.array([-2.0, -2.0, -1.5]), np.array([4.0, 0, 0]), np.array([0, 4.0, 0]), floor_n)
    origins = np.column_stack([rng.uniform(-2, 2, (rays, 2)), np.zeros(rays)])
    directions = np.column_stack([rng.normal(0, 0.3, (rays, 2)), -np.ones(rays)])
    return np.concatenate([sphere, floor]), origins, directions


def soup_scene(triangles, rng, rays):
    spacing = (8.0 / triangles) ** (1 / 3)  # mean distance between triangle centres in the 2 m cube
    tri = rng.uniform(-1, 1, (triangles, 1, 3)) + rng.normal(0, 0.5 * spacing, (triangles, 3, 3))
    return tri, rng.uniform(-3, 3, (rays, 3)), rng.normal(size=(rays, 3))


def bench_raycast(rays, repeats):
    rng = np.random.default_rng(0)
    print(f"\nRay casting, {rays:.0e} rays (first_hit / any_hit), best of {repeats}")
    print(f"{'scene':>6} {'tris':>7} {'build s':>8} {'depth':>5} {'first s':>8} {'rays/s':>9} {'any s':>7} "
          f"{'rays/s':>9} {'hit':>5} {'box/ray':>8} {'tri/ray':>8}")
    for name, make in (("pool", pool_scene), ("soup", soup_scene)):
        for count in (10_000, 100_000):
            tri, o, d = make(count, rng, rays)
            build, bvh = best_of(repeats, lambda tri=tri: TriangleBVH(tri))
            first, (_, k, _) = best_of(repeats, lambda bvh=bvh, o=o, d=d: bvh.first_hit(o, d))
            stats = dict(bvh.stats)
            anyt, _ = best_of(repeats, lambda bvh=bvh, o=o, d=d: bvh.any_hit(o, d))
            print(f"{name:>6} {len(tri):>7} {build:>8.3f} {bvh.depth:>5} {first:>8.3f} {rays / first:>9.3g} "
                  f"{anyt:>7.3f} {rays / anyt:>9.3g} {np.mean(k >= 0):>5.2f} {stats['box_tests'] / rays:>8.1f} "
                  f"{stats['triangle_tests'] / rays:>8.1f}")


# ------------------------------------------------------------------------------ 2. demo pool
BOARD_LO, BOARD_HI = np.array([-2.0, -1.45, 0.87]), np.array([-0.4, -0.95, 0.93])  # the diving board


def demo_receivers():
    """Floor, four walls, sphere 48×24 and the turned box of examples/pool_scene.py (T, 3, 3) each."""
    h, d, top = POOL_HALF, POOL_DEPTH, WALL_TOP
    floor = grid_quads(np.array([-h, -h, -d]), np.array([2 * h, 0, 0]), np.array([0, 2 * h, 0]), 1)
    walls = [grid_quads(np.array(c, float), np.array(u, float), np.array([0, 0, d + top]), 1)
             for c, u in (((-h, -h, -d), (0, 2 * h, 0)), ((h, -h, -d), (0, 2 * h, 0)),
                          ((-h, -h, -d), (2 * h, 0, 0)), ((-h, h, -d), (2 * h, 0, 0)))]
    sphere = uv_sphere(np.array([-0.6, 0.4, -1.0]), 0.4, 48, 24)
    box = box_triangles((0.5, -0.9, -1.5), (1.1, -0.3, -0.9), 0.5)
    return [floor, *walls, sphere, box]


def bench_pool(sizes, repeats):
    light = sun_light()
    receivers = demo_receivers()
    board = OccluderMesh("DivingBoard", box_triangles(BOARD_LO, BOARD_HI).reshape(-1, 3), np.arange(36).reshape(12, 3))
    ball_tri = uv_sphere(0.5 * (BOARD_LO + BOARD_HI), 0.4, 64, 40)  # 5120 triangles where the board is
    ball = OccluderMesh("Ball", ball_tri.reshape(-1, 3), np.arange(ball_tri.size // 3).reshape(-1, 3))
    aside = OccluderMesh("Aside", board.vertices + np.array([8.0, 0.0, 0.0]), board.triangles)
    texel_512 = shadows.bake_texel_size(receivers, 512)
    print(f"\nDemo pool: visibility, underwater shadow map, culling (best of {repeats}); bake texel at 512²: "
          f"{texel_512 * 1000:.1f} mm; receivers {sum(len(r) for r in receivers)} triangles")
    print(f"{'water':>6} {'verts':>6} {'occluder':>9} {'tris':>5} {'rays':>6} {'shadowed':>8} {'vis ms':>7}")
    rows = []
    for n in sizes:
        vertices, triangles = pool_mesh(n)
        normals = vertex_normals(vertices, triangles)
        for occluder in (board, ball, aside):
            stats = {}
            seconds, vis = best_of(repeats, lambda v=vertices, k=occluder, s=stats: shadows.vertex_light_visibility(
                v, light, [k], s))
            print(f"{n:>5}² {len(vertices):>6} {occluder.name:>9} {len(occluder.triangles):>5} {stats['rays']:>6} "
                  f"{stats['shadowed']:>8} {seconds * 1000:>7.1f}")
            if occluder is board:
                rows.append((n, vertices, triangles, normals, vis))
    skip, _ = best_of(repeats, lambda: shadows.occluders_overlap_water_in_light_space(rows[-1][1], [aside], light))
    print(f"  skip test alone (no overlap, {len(rows[-1][1])} vertices): {skip * 1000:.2f} ms")

    print(f"\n{'water':>6} {'texel mm':>8} {'map':>11} {'pairs':>8} {'build ms':>8} {'10⁶ lit ms':>10} "
          f"{'10⁶ frac ms':>11} {'reach rays':>10} {'reach ms':>8}")
    rng = np.random.default_rng(1)
    probe = np.column_stack([rng.uniform(-2, 2, (1_000_000, 2)), rng.uniform(-1.5, 0.0, 1_000_000)])
    for n, vertices, triangles, normals, _ in rows:
        beams = build_beams(vertices, triangles, normals, light, IOR)
        z_ref = float(vertices[:, 2].max())
        for texel in (0.01, texel_512):
            build, smap = best_of(repeats, lambda b=beams, z=z_ref, t=texel: shadows.UnderwaterShadowMap.build(
                receivers, b.flat_direction, z, t))
            lit, _ = best_of(repeats, lambda m=smap: m.lit(probe))
            frac, _ = best_of(1, lambda m=smap: m.lit_fraction(probe))
            stats = {}
            reach, _ = best_of(repeats, lambda b=beams, s=stats: shadows.refracted_reach(b, receivers, s))
            print(f"{n:>5}² {texel * 1000:>8.2f} {str(smap.shape[1]) + '×' + str(smap.shape[0]):>11} "
                  f"{smap.stats['pairs']:>8} {build * 1000:>8.1f} {lit * 1000:>10.1f} {frac * 1000:>11.1f} "
                  f"{stats['rays']:>10} {reach * 1000:>8.1f}")

    print("\nShadow culling under the diving board (hierarchy built for the whole mesh, ratios from the mesh)")
    print(f"{'water':>6} {'beams':>7} {'dropped':>7} {'partly':>7} {'S_min':>5} {'tested':>6} {'of':>6} "
          f"{'leaves':>6} {'culled':>6} {'flux %':>7} {'ms':>6}")
    for n, vertices, triangles, normals, vis in rows:
        free = build_beams(vertices, triangles, normals, light, IOR)
        beams = build_beams(vertices, triangles, normals, light, IOR, light_weights=vis)
        water = WaterMesh("Water", vertices, triangles, normals)
        hierarchy = BeamHierarchy.build(vertices, triangles).update(beams, -POOL_DEPTH)
        total_nodes = sum(hierarchy.buckets[0] * hierarchy.buckets[1] * 4 ** k for k in range(hierarchy.depth + 1))
        for s_min in (0.5, 0.65, 0.8, 1.0):
            seconds, result = best_of(repeats, lambda h=hierarchy, b=beams, v=vis, s=s_min, w=water:
                                      shadows.shadow_cull(h, b, v, s, water=w))
            st = result.stats
            print(f"{n:>5}² {len(beams):>7} {len(free) - len(beams):>7} {st['beams_partly_lit']:>7} {s_min:>5.2f} "
                  f"{st['nodes_tested']:>6} {total_nodes:>6} {st['leaves_culled']:>6} {st['beams_culled']:>6} "
                  f"{100 * st['flux_culled'] / beams.power.sum():>7.3f} {seconds * 1000:>6.1f}")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="shadows_core.py")
    parser.add_argument("--rays", type=int, default=1_000_000)
    parser.add_argument("--sizes", type=int, nargs="+", default=[120, 160, 200])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    started = time.perf_counter()
    bench_raycast(args.rays, args.repeats)
    bench_pool(args.sizes, args.repeats)
    print(f"\n(benchmark ran {time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()

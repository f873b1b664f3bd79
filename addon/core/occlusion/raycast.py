"""Ray casting against triangles: a bounding volume hierarchy built and traversed in numpy.

Build (``TriangleBVH``): a binary tree of axis-aligned boxes over the triangles, split one
level at a time for all nodes of the level together: each open node bins its triangles'
box centres into ``SAH_BINS`` slabs along its longest centre extent and cuts where the
surface area heuristic Σ area(child)·count(child) is least (identical centres: cut the
list in half). Nodes with at most ``LEAF_SIZE`` triangles are leaves. Triangles are
reordered so that every node owns one contiguous range.

Traversal is a wavefront: arrays of (ray, node) pairs are tested against node boxes
(slab test), pairs that survive at inner nodes become (ray, child) pairs, pairs at leaves
become (ray, triangle) pairs tested by Möller–Trumbore. Leaf pairs are tested nearest
box first, in up to ``LEAF_ROUNDS`` rounds, so ``first_hit`` prunes every pair whose box
starts beyond the best hit found so far and ``any_hit`` stops a ray at its first hit.
Rays go in chunks of ``RAY_CHUNK`` and any wavefront over ``PAIR_BUDGET`` pairs is split,
so memory stays bounded whatever the scene. No Python loop runs over rays, nodes or
triangles (only over levels, traversal steps and chunks).

Epsilon policy (float64 throughout, lengths in m, t in units of |direction|):
- a ray is x(t) = o + t·d and hits a triangle for t_min < t < t_max (strict);
- parallel or degenerate: |det| ≤ ``PARALLEL_EPS``·|d|·|e₁×e₂| (the sine of the angle
  between the ray and the triangle's plane below 10⁻¹²; zero-area triangles always) is a
  miss, so no division by a vanishing determinant;
- barycentric tolerance ``BARY_EPS``: u, v ≥ −ε and u + v ≤ 1 + ε, so a ray through a
  shared edge or vertex hits at least one of the triangles there (no cracks);
- node boxes grow by ``BOX_PAD`` × the scene's size each way, so flat boxes (an
  axis-aligned quad) and rounding never lose a triangle;
- rays with a non-finite origin or direction, or a zero direction, hit nothing.
"""

import numpy as np

from ..ranges import expand_ranges

LEAF_SIZE = 8  # most triangles per leaf
SAH_BINS = 16  # candidate cuts per node and level
MAX_SAH_LEVELS = 48  # deeper levels cut lists in half (bounded depth on pathological input)
RAY_CHUNK = 1 << 15  # rays traversed together
PAIR_BUDGET = 1 << 21  # most (ray, node) pairs in one wavefront step
LEAF_ROUNDS = 4  # nearest-first rounds of leaf tests per step; the rest are tested at once
PARALLEL_EPS = 1e-12
BARY_EPS = 1e-10
BOX_PAD = 1e-9


class TriangleBVH:
    """A BVH over triangles (T, 3, 3) (m, any frame); ``any_hit`` and ``first_hit`` cast rays.

    Attributes: ``node_lo``, ``node_hi`` (N, 3) node boxes (padded), ``node_child`` (N,)
    first child (the second is next to it; −1 for a leaf), ``node_start``, ``node_count``
    (N,) the node's range of ``order``; ``order`` (T,) input triangle of each sorted slot;
    ``depth`` levels.
    """

    def __init__(self, triangles, leaf_size=LEAF_SIZE, bins=SAH_BINS):
        tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
        if not np.all(np.isfinite(tri)):
            raise ValueError("triangles hold NaN or infinite coordinates")
        self.triangle_count = len(tri)
        self.leaf_size = max(1, int(leaf_size))
        self._build(tri, max(2, int(bins)))
        p0 = tri[self.order, 0]
        e1, e2 = tri[self.order, 1] - p0, tri[self.order, 2] - p0
        # Structure of arrays (one contiguous row per coordinate): 1-D gathers are the fast ones.
        self._v0, self._e1, self._e2 = (np.ascontiguousarray(a.T) for a in (p0, e1, e2))
        self._normal_len = np.linalg.norm(np.cross(e1, e2), axis=1)
        self._lo, self._hi = np.ascontiguousarray(self.node_lo.T), np.ascontiguousarray(self.node_hi.T)
        self.stats = {"rays": 0, "box_tests": 0, "triangle_tests": 0}

    @classmethod
    def from_mesh(cls, vertices, faces, **kwargs):
        """BVH of an indexed mesh: vertices (V, 3) m, faces (T, 3) vertex indices."""
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        return cls(vertices[faces], **kwargs)

    # ------------------------------------------------------------------ build
    def _build(self, tri, bins):
        count = len(tri)
        box_lo, box_hi = tri.min(axis=1), tri.max(axis=1)
        centre = 0.5 * (box_lo + box_hi)
        order = np.arange(count, dtype=np.int64)
        lo = [box_lo.min(axis=0, keepdims=True) if count else np.zeros((1, 3))]
        hi = [box_hi.max(axis=0, keepdims=True) if count else np.zeros((1, 3))]
        start, size = [np.zeros(1, np.int64)], [np.array([count], np.int64)]
        child = [np.full(1, -1, np.int64)]
        level_nodes = np.zeros(1, np.int64)  # ids of the nodes of the current level
        next_id, level = 1, 0
        while True:
            s, n = np.concatenate(start)[level_nodes], np.concatenate(size)[level_nodes]
            split = n > self.leaf_size
            if not split.any():
                break
            parents, s, n = level_nodes[split], s[split], n[split]
            left = self._split(order, s, n, box_lo, box_hi, centre, bins, level >= MAX_SAH_LEVELS)
            kids_start = np.stack([s, s + left], axis=1).ravel()
            kids_size = np.stack([left, n - left], axis=1).ravel()
            owner, rank = expand_ranges(kids_size)
            slots = order[kids_start[owner] + rank]
            seg = np.cumsum(kids_size) - kids_size
            lo.append(np.minimum.reduceat(box_lo[slots], seg, axis=0))
            hi.append(np.maximum.reduceat(box_hi[slots], seg, axis=0))
            start.append(kids_start)
            size.append(kids_size)
            child.append(np.full(len(kids_size), -1, np.int64))
            ids = next_id + np.arange(len(kids_size), dtype=np.int64)
            child_all = np.concatenate(child)
            child_all[parents] = ids[0::2]
            child = [child_all]
            next_id += len(kids_size)
            level_nodes = ids
            level += 1
        self.depth = level
        self.order = order
        scale = max(float(np.abs(np.concatenate(lo)).max(initial=0.0)),
                    float(np.abs(np.concatenate(hi)).max(initial=0.0)), 1e-30)
        pad = BOX_PAD * scale
        self.node_lo = np.concatenate(lo) - pad
        self.node_hi = np.concatenate(hi) + pad
        self.node_child = np.concatenate(child)
        self.node_start = np.concatenate(start)
        self.node_count = np.concatenate(size)
        if count == 0:
            self.node_lo[:] = np.inf  # an empty tree: no ray enters its root
            self.node_hi[:] = -np.inf

    @staticmethod
    def _split(order, s, n, box_lo, box_hi, centre, bins, halve):
        """Reorder each node's slots of ``order`` (starts s, sizes n) by SAH bin along its
        longest centre axis and return the size of its left part (in place on ``order``)."""
        owner, rank = expand_ranges(n)
        pos = s[owner] + rank
        tri = order[pos]
        seg = np.cumsum(n) - n
        c = centre[tri]
        c_lo = np.minimum.reduceat(c, seg, axis=0)
        c_hi = np.maximum.reduceat(c, seg, axis=0)
        extent = c_hi - c_lo
        axis = np.argmax(extent, axis=1)
        width = extent[np.arange(len(n)), axis]
        key = c[np.arange(len(tri)), axis[owner]]
        safe = np.where(width > 0.0, width, 1.0)
        b = np.clip(((key - c_lo[owner, axis[owner]]) * (bins / safe[owner])).astype(np.int64), 0, bins - 1)
        b[width[owner] <= 0.0] = 0
        group = owner * bins + b
        sort = np.argsort(group, kind="stable")
        tri, group = tri[sort], group[sort]
        order[pos] = tri  # owners stay in place: each node's slots are reordered by bin
        counts = np.bincount(group, minlength=len(n) * bins).reshape(len(n), bins)
        nonempty = np.flatnonzero(counts.ravel())
        first = np.searchsorted(group, nonempty)
        bin_lo = np.full((len(n) * bins, 3), np.inf)
        bin_hi = np.full((len(n) * bins, 3), -np.inf)
        bin_lo[nonempty] = np.minimum.reduceat(box_lo[tri], first, axis=0)
        bin_hi[nonempty] = np.maximum.reduceat(box_hi[tri], first, axis=0)
        bin_lo, bin_hi = bin_lo.reshape(len(n), bins, 3), bin_hi.reshape(len(n), bins, 3)
        left_n = np.cumsum(counts, axis=1)[:, :-1]  # (nodes, bins − 1): cut after bin i
        right_n = n[:, None] - left_n
        left_a = _area(np.minimum.accumulate(bin_lo, axis=1), np.maximum.accumulate(bin_hi, axis=1))[:, :-1]
        right_a = _area(np.minimum.accumulate(bin_lo[:, ::-1], axis=1),
                        np.maximum.accumulate(bin_hi[:, ::-1], axis=1))[:, ::-1][:, 1:]
        with np.errstate(invalid="ignore"):
            cost = np.where((left_n > 0) & (right_n > 0), left_a * left_n + right_a * right_n, np.inf)
        best = np.argmin(cost, axis=1)
        left = left_n[np.arange(len(n)), best]
        fallback = ~np.isfinite(cost[np.arange(len(n)), best]) | halve
        left[fallback] = n[fallback] // 2
        return left

    # ------------------------------------------------------------------ queries
    def any_hit(self, origins, directions, t_max=np.inf, t_min=0.0):
        """(R,) True where the ray o + t·d meets a triangle at some t_min < t < t_max
        (shadow rays). origins, directions (R, 3); t_max, t_min scalars or (R,)."""
        hit, _, _, _ = self._cast(origins, directions, t_max, t_min, first=False)
        return hit

    def first_hit(self, origins, directions, t_max=np.inf, t_min=0.0):
        """Nearest hit of each ray with t_min < t < t_max: ``(t, triangle, barycentrics)``.

        t (R,) ray parameter (m for unit directions), inf where nothing is hit; triangle
        (R,) index into the input triangles, −1 where nothing is hit; barycentrics (R, 3)
        (b₀, b₁, b₂) of the hit point Σ bᵢ·pᵢ on that triangle's corners (zeros on a miss).
        """
        _, t, tri, uv = self._cast(origins, directions, t_max, t_min, first=True)
        found = tri >= 0
        triangle = np.full(len(tri), -1, dtype=np.int64)
        triangle[found] = self.order[tri[found]]
        u, v = np.clip(uv[:, 0], 0.0, 1.0), np.clip(uv[:, 1], 0.0, 1.0)
        total = np.maximum(u + v, 1.0)
        u, v = u / total, v / total
        bary = np.where(found[:, None], np.stack([1.0 - u - v, u, v], axis=1), 0.0)
        return t, triangle, bary

    def _cast(self, origins, directions, t_max, t_min, first):
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        count = len(o)
        self.stats = {"rays": count, "box_tests": 0, "triangle_tests": 0}
        t_max = np.broadcast_to(np.asarray(t_max, dtype=np.float64), (count,))
        t_min = np.broadcast_to(np.asarray(t_min, dtype=np.float64), (count,))
        hit = np.zeros(count, dtype=bool)
        best_t = np.full(count, np.inf)
        best_tri = np.full(count, -1, dtype=np.int64)
        best_uv = np.zeros((count, 2))
        for a in range(0, count, RAY_CHUNK):
            b = min(count, a + RAY_CHUNK)
            rays = _Rays(o[a:b], d[a:b], t_min[a:b], t_max[a:b])
            self._traverse(rays, first)
            hit[a:b] = rays.tri >= 0
            best_t[a:b] = np.where(rays.tri >= 0, rays.best, np.inf)
            best_tri[a:b] = rays.tri
            best_uv[a:b] = rays.uv
        return hit, best_t, best_tri, best_uv

    def _traverse(self, rays, first):
        if self.triangle_count == 0:
            return
        live = np.flatnonzero(rays.valid)
        stack = [(live, np.zeros(len(live), dtype=np.int64))]
        while stack:
            ray, node = stack.pop()
            if len(ray) > PAIR_BUDGET:
                half = len(ray) // 2
                stack.append((ray[half:], node[half:]))
                stack.append((ray[:half], node[:half]))
                continue
            if not first:
                alive = rays.tri[ray] < 0
                ray, node = ray[alive], node[alive]
            t_near = self._box_entry(rays, ray, node)
            keep = t_near < rays.best[ray]
            ray, node, t_near = ray[keep], node[keep], t_near[keep]
            kids = self.node_child[node]
            leaf = kids < 0
            if leaf.any():
                self._leaf_rounds(rays, ray[leaf], node[leaf], t_near[leaf], first)
            inner = ~leaf
            if inner.any():
                k = kids[inner]
                stack.append((np.repeat(ray[inner], 2), np.stack([k, k + 1], axis=1).ravel()))

    def _box_entry(self, rays, ray, node):
        """Entry parameter (n,) of each ray into each node's box over [t_min, best]; inf on a miss."""
        self.stats["box_tests"] += len(ray)
        near = rays.t_min[ray]
        far = rays.best[ray]
        for axis in range(3):
            o, inv = rays.origin[axis][ray], rays.inverse[axis][ray]
            t1 = (self._lo[axis][node] - o) * inv
            t2 = (self._hi[axis][node] - o) * inv
            np.maximum(near, np.minimum(t1, t2), out=near)
            np.minimum(far, np.maximum(t1, t2), out=far)
        return np.where(near <= far, near, np.inf)

    def _leaf_rounds(self, rays, ray, node, t_near, first):
        """Triangle tests of (ray, leaf) pairs, each ray's leaves nearest first."""
        order = np.lexsort((t_near, ray))
        ray, node, t_near = ray[order], node[order], t_near[order]
        new_ray = np.concatenate([[True], ray[1:] != ray[:-1]])
        group_start = np.maximum.accumulate(np.where(new_ray, np.arange(len(ray)), 0))
        rank = np.arange(len(ray)) - group_start
        for round_ in range(LEAF_ROUNDS):
            sel = rank == round_ if round_ < LEAF_ROUNDS - 1 else rank >= round_
            if not sel.any():
                break
            r, n, tn = ray[sel], node[sel], t_near[sel]
            alive = tn < rays.best[r] if first else rays.tri[r] < 0
            if alive.any():
                self._test_triangles(rays, r[alive], n[alive], first)

    def _test_triangles(self, rays, ray, leaf, first):
        """Möller–Trumbore for every (ray, triangle of leaf) pair; updates the rays' hits."""
        owner, rank = expand_ranges(self.node_count[leaf])
        tri = self.node_start[leaf][owner] + rank
        ray = ray[owner]
        self.stats["triangle_tests"] += len(ray)
        ox, oy, oz = (c[ray] for c in rays.origin)
        dx, dy, dz = (c[ray] for c in rays.direction)
        ax, ay, az = (c[tri] for c in self._e1)
        bx, by, bz = (c[tri] for c in self._e2)
        px, py, pz = dy * bz - dz * by, dz * bx - dx * bz, dx * by - dy * bx  # p = d × e₂
        det = ax * px + ay * py + az * pz
        ok = np.abs(det) > PARALLEL_EPS * rays.length[ray] * self._normal_len[tri]
        inv_det = np.divide(1.0, det, out=np.zeros_like(det), where=ok)
        sx, sy, sz = ox - self._v0[0][tri], oy - self._v0[1][tri], oz - self._v0[2][tri]
        u = (sx * px + sy * py + sz * pz) * inv_det
        qx, qy, qz = sy * az - sz * ay, sz * ax - sx * az, sx * ay - sy * ax  # q = s × e₁
        v = (dx * qx + dy * qy + dz * qz) * inv_det
        t = (bx * qx + by * qy + bz * qz) * inv_det
        hit = (ok & (u >= -BARY_EPS) & (v >= -BARY_EPS) & (u + v <= 1.0 + BARY_EPS)
               & (t > rays.t_min[ray]) & (t < rays.best[ray]))
        if not hit.any():
            return
        ray, tri, t, u, v = ray[hit], tri[hit], t[hit], u[hit], v[hit]
        if first:
            np.minimum.at(rays.best, ray, t)
            win = t == rays.best[ray]
            ray, tri, u, v = ray[win], tri[win], u[win], v[win]
        else:
            rays.best[ray] = t
        rays.tri[ray] = tri
        rays.uv[ray] = np.stack([u, v], axis=1)


class _Rays:
    """One chunk of rays and their best hits so far (``best``: t, starting at t_max)."""

    def __init__(self, origin, direction, t_min, t_max):
        self.origin = np.ascontiguousarray(origin.T)  # (3, n): one row per coordinate
        self.direction = np.ascontiguousarray(direction.T)
        self.length = np.linalg.norm(direction, axis=1)
        self.valid = (np.all(np.isfinite(origin), axis=1) & np.all(np.isfinite(direction), axis=1)
                      & (self.length > 0.0) & ~np.isnan(t_min) & ~np.isnan(t_max) & (t_max > t_min))
        tiny = np.abs(direction) < 1e-200  # parallel to a slab: a huge finite inverse keeps signs
        safe = np.where(tiny, np.copysign(1e-200, direction), direction)
        with np.errstate(over="ignore", invalid="ignore"):
            self.inverse = np.ascontiguousarray(np.where(self.valid[:, None], 1.0 / safe, 0.0).T)
        self.t_min = np.where(self.valid, t_min, 0.0)
        self.best = np.where(self.valid, t_max, -np.inf).astype(np.float64)
        self.tri = np.full(len(origin), -1, dtype=np.int64)
        self.uv = np.zeros((len(origin), 2))


def _area(lo, hi):
    """Surface area of boxes (…, 3); 0 for empty ones (lo > hi)."""
    size = np.maximum(hi - lo, 0.0)
    size = np.where(np.isfinite(size), size, 0.0)
    return 2.0 * (size[..., 0] * size[..., 1] + size[..., 1] * size[..., 2] + size[..., 2] * size[..., 0])

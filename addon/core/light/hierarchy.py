"""Hierarchical light volumes: parent beams over a quadtree of the water's triangles.

Barczak & Olano §3.3. Preprocess (``BeamHierarchy.build`` or ``for_beams``): a
regular grid of buckets over the water's xy bounds, each a full quadtree of ``depth``
levels, so every level is a regular grid of nodes. A triangle belongs to the leaf that
holds its lowest-numbered vertex (for a row-major grid mesh, its bottom-left vertex, as in
the paper), so the assignment needs no triangle ids and survives beams that are dropped.
Nodes are numbered bucket-major, Morton order inside a bucket: the children of node n are
4n … 4n+3 on the next level, and every node owns one contiguous range of beams once the
beams are sorted by leaf.

Per frame (``update``): each beam is bounded by the sheared prism swept by its
cross-section q_i(z) = p_i + d_i (z − p_i.z)/d_i.z between z_bottom (the deepest plane a
receiver needs) and Z, the highest water vertex. q_i(z) is linear in z, so the prism is the
convex hull of the beam's six *bounding points* q_i(Z) and q_i(z_bottom), and it contains
everything the exact per-pixel test can light (points xy ∈ q₀q₁q₂(z) at heights
z_bottom ≤ z ≤ the water triangle), the surface vertices p_i included. A node's *parent
beam* is the convex hull of two axis-aligned rectangles: the bounding rectangle of its
beams' q_i(Z) at height Z and that of their q_i(z_bottom) at z_bottom (8 corners, see
``parent_hulls``): a leaf's from its beams, an interior node's from its four children. Its
cross-section at height z is the rectangle interpolated linearly between the two, which
holds the cross-section of every beam below it.

Culling and clamping (``cull_and_clamp``) go top-down, one numpy pass per level. What
they compute, per beam (the flat mode's tests, ``hierarchical=False``):

- receivers' boxes: a beam hits a box when, over the box's height range clipped to
  [z_bottom, beam top], the xy bounding box of its cross-sections overlaps the box's xy
  (6 points: the cross-sections at both ends). Its clamped span [z_lo, z_hi] is the hull
  of its hit boxes' height ranges, so clipped; a beam that hits no box is dropped.
- frustum: a beam is culled when its *piece* (the beam between z_lo and z_hi: six corners
  q_i(z_lo), q_i(z_hi)) is wholly outside one plane. Culling the clamped piece rather than
  the whole beam is tighter (a beam that only lights the floor is culled where the floor
  is out of view) and makes the planes decisive for whole nodes. The flat mode first drops
  whole beams outside a plane (a cheap pre-cull that cannot change the result).

The hierarchy decides whole nodes where it can, and tests beams only in undecided leaves:

- a node misses a box when its parent beam's slab misses it; it hits it for every beam when
  each of the beam-level test's four overlap conditions holds for its whole cross-section at
  one height every beam under it reaches (the paper's "parent beam inside the box at some
  depth"; a wall, a box of zero thickness, is hit that way too);
- a node is culled when its parent beam's piece over the heights its beams may be drawn at
  (from its hit and undecided boxes) is outside a plane; a plane it is wholly inside is not
  tested again below it;
- node decisions keep a margin of ``MARGIN`` × the scene's size, so they imply the
  beam-level results despite rounding: both modes return the same beams and the same spans,
  bit for bit.

No Python loop runs over nodes or beams: only over levels, planes and boxes.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ..ranges import expand_ranges

LEAF_SIZE = 32  # target triangles per leaf
MIN_BUCKETS_PER_SIDE = 4  # buckets along the water's shorter side (at least)
MARGIN = 1e-9  # node-level decisions keep this margin, relative to the scene's size

# Columns of a level's node bounds: top rectangle at Z, bottom rectangle at z_bottom,
# lowest and highest beam top (m).
TLX, TLY, THX, THY, BLX, BLY, BHX, BHY, ZMIN, ZMAX = range(10)
_NEGATED = [THX, THY, BHX, BHY, ZMAX]  # kept negated while reducing with one minimum

MISS, HIT, OPEN = 0, 1, 2  # state of a (node, box) pair


def perspective_matrix(fov_y_degrees, aspect, near, far):
    """OpenGL projection (camera → clip, −w ≤ x, y, z ≤ w), camera looking along −z."""
    f = 1.0 / np.tan(np.radians(fov_y_degrees) / 2.0)
    return np.array([[f / aspect, 0.0, 0.0, 0.0],
                     [0.0, f, 0.0, 0.0],
                     [0.0, 0.0, (far + near) / (near - far), 2.0 * far * near / (near - far)],
                     [0.0, 0.0, -1.0, 0.0]])


def look_at_matrix(eye, target, up=(0.0, 0.0, 1.0)):
    """View matrix (world → camera) of a camera at ``eye`` looking at ``target``."""
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    side = np.cross(forward, up)
    if np.linalg.norm(side) < 1e-9:  # looking along ``up``: any side will do
        side = np.cross(forward, (0.0, 1.0, 0.0))
    side /= np.linalg.norm(side)
    true_up = np.cross(side, forward)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = side, true_up, -forward
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def frustum_planes(matrix, normalize=True):
    """Frustum half-spaces (6, 4) of a 4×4 water-local → clip matrix (Gribb–Hartmann).

    OpenGL clip convention −w ≤ x, y, z ≤ w; a point x is inside plane (a, b, c, d) when
    a·x + b·y + c·z + d ≥ 0. Order: left, right, bottom, top, near, far. With ``normalize``
    each (a, b, c) has unit length, so the values are distances in metres.
    """
    m = np.asarray(matrix, dtype=np.float64).reshape(4, 4)
    planes = np.stack([m[3] + m[0], m[3] - m[0], m[3] + m[1], m[3] - m[1], m[3] + m[2], m[3] - m[2]])
    if normalize:
        planes /= np.maximum(np.linalg.norm(planes[:, :3], axis=1, keepdims=True), 1e-300)
    return planes


@dataclass
class CullResult:
    """Output of ``cull_and_clamp``; unpacks as ``rows, z_lo, z_hi, stats``.

    rows: (N,) indices into the beam set of the beams to draw (in no particular order);
    z_lo, z_hi: (N,) the height span of each that can reach a receiver (m);
    stats: counters of the work done (see ``BeamHierarchy.cull_and_clamp``).
    """

    rows: np.ndarray
    z_lo: np.ndarray
    z_hi: np.ndarray
    stats: dict = field(default_factory=dict)

    def __iter__(self):
        return iter((self.rows, self.z_lo, self.z_hi, self.stats))

    def sorted(self):
        """The same result with rows in increasing order."""
        order = np.argsort(self.rows, kind="stable")
        return CullResult(self.rows[order], self.z_lo[order], self.z_hi[order], self.stats)


class BeamHierarchy:
    """Quadtrees of parent beams over a water mesh (see the module docstring).

    Attributes after ``build``: ``depth`` (levels below the buckets), ``buckets`` (gx, gy),
    ``leaf_of_vertex`` (V,) leaf of each water vertex, ``bounds`` (the xy box gridded).
    After ``update``: ``z_bottom``, ``z_top`` (Z), ``timing`` (seconds: ``beams`` for the
    per-beam bounding points that both modes need, ``nodes`` for the hierarchy itself).
    """

    def __init__(self, leaf_of_vertex, buckets, depth, bounds, triangle_count):
        self.leaf_of_vertex = leaf_of_vertex
        self.buckets = (int(buckets[0]), int(buckets[1]))
        self.depth = int(depth)
        self.bounds = bounds
        self.vertex_count = len(leaf_of_vertex)
        self.triangle_count = int(triangle_count)
        self.leaf_count = self.buckets[0] * self.buckets[1] * 4 ** self.depth
        self.timing = {}
        self._state = None
        self._pending = None  # beam vertex ids whose parent beams ``update`` deferred
        self._sort_cache = None

    # ------------------------------------------------------------------ preprocess
    @classmethod
    def build(cls, vertices, triangles, depth=None, leaf_size=LEAF_SIZE, buckets=None):
        """Quadtrees for a water mesh: ``vertices`` (V, 2 or 3) xy(z) in water space (m),
        ``triangles`` (T, 3) vertex indices.

        depth: levels below the buckets (default: chosen so a leaf holds ≈ ``leaf_size``
        triangles, with at least ``MIN_BUCKETS_PER_SIDE`` buckets along the shorter side);
        buckets: (gx, gy) root grid (default: square-ish buckets). Rebuild when the mesh's
        topology changes (``fits``); the vertices may move freely between frames.
        """
        vertices = np.asarray(vertices, dtype=np.float64)
        triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        xy = vertices[:, :2]
        used = xy[triangles.ravel()] if len(triangles) else xy
        lo = used.min(axis=0) if len(used) else np.zeros(2)
        hi = used.max(axis=0) if len(used) else np.ones(2)
        size = hi - lo
        size = np.maximum(size, max(float(size.max()), 1.0) * 1e-9)
        leaves = max(1.0, len(triangles) / float(leaf_size))
        cell = np.sqrt(size[0] * size[1] / leaves)
        n_leaf = np.maximum(1, np.round(size / cell)).astype(np.int64)
        if depth is None:
            if buckets is None:
                depth = max(0, int(np.floor(np.log2(max(n_leaf.min() / MIN_BUCKETS_PER_SIDE, 1.0)))))
            else:
                per_bucket = leaves / (int(buckets[0]) * int(buckets[1]))
                depth = max(0, int(np.round(np.log(max(per_bucket, 1.0)) / np.log(4.0))))
        depth = int(depth)
        if buckets is None:
            buckets = np.maximum(1, np.ceil(n_leaf / 2 ** depth)).astype(np.int64)
        gx, gy = int(buckets[0]), int(buckets[1])
        nx, ny = gx << depth, gy << depth
        ix = np.clip(np.floor((xy[:, 0] - lo[0]) * (nx / size[0])).astype(np.int64), 0, nx - 1)
        iy = np.clip(np.floor((xy[:, 1] - lo[1]) * (ny / size[1])).astype(np.int64), 0, ny - 1)
        mask = (1 << depth) - 1
        local = _morton(ix & mask, iy & mask, depth)
        leaf = ((iy >> depth) * gx + (ix >> depth)) * (4 ** depth) + local
        leaf = leaf.astype(np.int32 if gx * gy * 4 ** depth < 2 ** 31 else np.int64)
        return cls(leaf, (gx, gy), depth, np.stack([lo, lo + size]), len(triangles))

    @classmethod
    def for_beams(cls, beams, depth=None, leaf_size=LEAF_SIZE, buckets=None):
        """``build`` from a beam set alone: its vertex ids and top vertices stand in for the
        mesh (vertices no beam uses are placed at the first beam's first vertex)."""
        ids = np.asarray(beams.vertex_ids, dtype=np.int64)
        count = int(ids.max()) + 1 if ids.size else 0
        xy = np.empty((count, 2))
        if ids.size:
            xy[:] = beams.top[0, 0, :2]
            xy[ids.ravel()] = beams.top[:, :, :2].reshape(-1, 2)
        return cls.build(xy, ids, depth=depth, leaf_size=leaf_size, buckets=buckets)

    def fits(self, vertices, triangles):
        """True when this hierarchy serves a mesh of these vertex and triangle counts."""
        return len(vertices) == self.vertex_count and len(triangles) == self.triangle_count

    # ------------------------------------------------------------------ per frame
    def update(self, beams, z_bottom, levels=True):
        """Bounding points of every beam and parent beams of every node for this frame.

        beams: a ``BeamSet`` of this mesh (any subset of its triangles, ``vertex_ids`` as
        built); z_bottom: the deepest height a receiver needs (m, water space). levels: build
        the parent beams now; False: on the first query that needs them (hierarchical culling,
        a frustum, ``node_bounds`` …), so a frame whose queries are all flat never builds them
        (the results are the same either way). Returns self.
        """
        started = time.perf_counter()
        state = _BoundsState(beams, float(z_bottom), self._state)
        beams_done = time.perf_counter()
        if state.count and int(beams.vertex_ids.max()) >= self.vertex_count:
            raise ValueError("beam vertex ids exceed the mesh this hierarchy was built for")
        self._state = state
        self._pending = np.asarray(beams.vertex_ids) if state.count else None
        self.timing = {"beams": beams_done - started, "nodes": 0.0}
        if levels:
            self._levels()
        return self

    @property
    def levels_built(self):
        """True when this frame's parent beams exist (``update(levels=False)`` defers them)."""
        return self._state is not None and self._pending is None

    def _levels(self):
        """This frame's parent beams, built now if ``update`` deferred them; returns the state."""
        pending = self._pending
        if pending is not None:
            started = time.perf_counter()
            self._build_levels(self._state, pending)
            self._pending = None
            self.timing["nodes"] = self.timing.get("nodes", 0.0) + time.perf_counter() - started
        return self._state

    def _build_levels(self, state, vertex_ids):
        ids = vertex_ids
        key = self.leaf_of_vertex[np.minimum(np.minimum(ids[:, 0], ids[:, 1]), ids[:, 2])]
        cache = self._sort_cache
        if cache is None or len(cache.key) != len(key) or not np.array_equal(cache.key, key):
            cache = self._sort_cache = _LeafSort(key, self.leaf_count)
        state.leaf = key
        state.order = cache.order
        # Per-beam extremes (10, M), all as minima (maxima negated); reduced first over runs
        # of consecutive beams in one leaf (long runs in a grid mesh), then over each leaf.
        if state.per_beam is None:
            state.per_beam = np.empty((10, state.count))
        per_beam = state.per_beam
        for lo_row, hi_row, x in ((TLX, THX, state.qtx), (TLY, THY, state.qty),
                                  (BLX, BHX, state.qbx), (BLY, BHY, state.qby)):
            np.minimum(np.minimum(x[0], x[1], out=per_beam[lo_row]), x[2], out=per_beam[lo_row])
            np.maximum(np.maximum(x[0], x[1], out=per_beam[hi_row]), x[2], out=per_beam[hi_row])
            np.negative(per_beam[hi_row], out=per_beam[hi_row])
        per_beam[ZMIN] = state.ztop
        np.negative(state.ztop, out=per_beam[ZMAX])
        runs = np.minimum.reduceat(per_beam, cache.run_starts, axis=1)
        leaf = np.full((self.leaf_count, 10), np.inf)
        leaf[cache.filled] = np.minimum.reduceat(runs[:, cache.run_order], cache.run_leaf_starts, axis=1).T
        mins, level_counts = [leaf], [cache.counts]
        for _ in range(self.depth):
            mins.insert(0, mins[0].reshape(-1, 4, 10).min(axis=1))
            level_counts.insert(0, level_counts[0].reshape(-1, 4).sum(axis=1))
        state.levels = []
        for level, (m, c) in enumerate(zip(mins, level_counts)):
            m[:, _NEGATED] *= -1.0
            state.levels.append((m, c, cache.starts[:: 4 ** (self.depth - level)]))
        root = mins[0][level_counts[0] > 0]
        extent = np.abs(root[:, :BHY + 1]).max() if len(root) else 0.0
        state.scale = max(extent, abs(state.z_top), abs(state.z_bottom), 1e-30)
        state.eps = MARGIN * state.scale

    @property
    def z_bottom(self):
        return self._state.z_bottom

    @property
    def z_top(self):
        return self._state.z_top

    def beam_points(self):
        """(M, 6, 3) the bounding points of every beam: q_i(Z) then q_i(z_bottom)."""
        f = self._state
        top = np.stack([f.qtx.T, f.qty.T, np.full_like(f.qtx.T, f.z_top)], axis=-1)
        bottom = np.stack([f.qbx.T, f.qby.T, np.full_like(f.qbx.T, f.z_bottom)], axis=-1)
        return np.concatenate([top, bottom], axis=1)

    def node_of_beams(self, level=None):
        """(M,) the node of every beam on ``level`` (default: its leaf)."""
        level = self.depth if level is None else level
        return self._levels().leaf.astype(np.int64) >> (2 * (self.depth - level))

    def node_bounds(self, level):
        """(bounds (n, 10), beam counts (n,)) of the nodes on ``level`` (columns TLX …)."""
        bounds, counts, _ = self._levels().levels[level]
        return bounds, counts

    def parent_hulls(self, level):
        """(n, 8, 3) corners of the parent beams on ``level``: the top rectangle at Z, then the
        bottom rectangle at z_bottom (empty nodes hold infinities)."""
        f = self._levels()
        b = f.levels[level][0]
        corners = []
        for (lx, hx, ly, hy), z in (((TLX, THX, TLY, THY), f.z_top), ((BLX, BHX, BLY, BHY), f.z_bottom)):
            for x, y in ((lx, ly), (hx, ly), (hx, hy), (lx, hy)):
                corners.append(np.stack([b[:, x], b[:, y], np.full(len(b), z)], axis=-1))
        return np.stack(corners, axis=1)

    # ------------------------------------------------------------------ culling, clamping
    def cull_and_clamp(self, planes, boxes, hierarchical=True, pad=0.0):
        """Beams to draw and the height span each can reach a receiver in.

        planes: (K, 4) frustum half-spaces in water space (``frustum_planes``), inside
        where a·x + b·y + c·z + d ≥ 0 (K = 0: no culling); boxes: (B, 2, 3) receivers'
        bounding boxes (min, max) in water space, none reaching below z_bottom; pad:
        grow every box by this much (m) each way (clipped at z_bottom), e.g. to absorb float32
        rounding on the GPU. Returns a ``CullResult`` (``rows, z_lo, z_hi, stats``); the
        same beams and spans in both modes. stats: ``beams``, ``kept``,
        ``beam_plane_tests`` and ``beam_box_tests`` (beam-level tests run), and in the
        hierarchical mode ``node_tests``, ``nodes_outside``, ``nodes_inside`` (wholly outside
        a plane / newly inside every plane), ``node_box_hits``, ``node_box_misses`` (pairs
        decided for all their beams), ``nodes_no_receiver``, ``nodes_decided`` (drawn
        without beam-level tests), ``leaves_tested``; in the flat mode ``visible`` (beams not
        wholly outside a plane: the view's visible fraction, before receivers count).
        """
        f = self._state
        if f is None:
            raise RuntimeError("call update() before cull_and_clamp()")
        planes = np.asarray(planes, dtype=np.float64).reshape(-1, 4)
        boxes = np.array(boxes, dtype=np.float64).reshape(-1, 2, 3)
        if np.any(boxes[:, 0] > boxes[:, 1]):
            raise ValueError("a receiver box has min > max")
        if np.any(boxes[:, 0, 2] < f.z_bottom):
            raise ValueError(f"a receiver box reaches below z_bottom = {f.z_bottom} m: update() with a deeper one")
        if pad:
            boxes[:, 0] -= pad
            boxes[:, 1] += pad
            boxes[:, 0, 2] = np.maximum(boxes[:, 0, 2], f.z_bottom)
        if hierarchical or len(planes):  # the node bounds (and the scene's scale the margins use)
            f = self._levels()
        stats = {"mode": "hierarchical" if hierarchical else "flat", "beams": f.count,
                 "beam_plane_tests": 0, "beam_box_tests": 0}
        if f.count == 0 or len(boxes) == 0 or f.z_top <= f.z_bottom:
            empty = np.zeros(0)
            stats["kept"] = 0
            return CullResult(np.zeros(0, np.int64), empty, empty.copy(), stats)
        if hierarchical:
            result = self._hierarchical(planes, boxes, stats)
        else:
            result = self._flat(planes, boxes, stats)
        stats["kept"] = len(result.rows)
        return result

    def _flat(self, planes, boxes, stats):
        f = self._state
        margins = _plane_margins(planes, f.scale)
        # Whole beams outside a plane (by the margin) first: their pieces are outside too.
        outside = np.zeros(f.count, dtype=bool)
        for plane, margin in zip(planes, margins):
            outside |= f.outside(plane, margin)
        stats["beam_plane_tests"] = f.count * len(planes)
        visible = np.flatnonzero(~outside)
        stats["visible"] = len(visible)
        arrays = f.box_arrays(None if len(visible) == f.count else visible)
        z_lo = np.full(len(visible), np.inf)
        z_hi = np.full(len(visible), -np.inf)
        for box in boxes:
            hit, u, v = _box_test(*arrays, f.z_bottom, box)
            z_lo = np.where(hit, np.minimum(z_lo, u), z_lo)
            z_hi = np.where(hit, np.maximum(z_hi, v), z_hi)
        stats["beam_box_tests"] = len(visible) * len(boxes)
        keep = z_lo <= z_hi
        if not keep.all():
            keep = np.flatnonzero(keep)
            arrays = [np.take(a, keep, axis=-1) for a in arrays]
            visible, z_lo, z_hi = visible[keep], z_lo[keep], z_hi[keep]
        rows = visible
        culled = np.zeros(len(rows), dtype=bool)
        if len(planes):
            piece = _piece(*arrays[:4], z_lo, z_hi, f.z_bottom)
            for plane in planes:
                culled |= _piece_outside(piece, plane)
        stats["beam_plane_tests"] += len(rows) * len(planes)
        return CullResult(rows[~culled], z_lo[~culled], z_hi[~culled], stats)

    def _hierarchical(self, planes, boxes, stats):
        f = self._state
        count_k, count_b = len(planes), len(boxes)
        margins = _plane_margins(planes, f.scale)
        box_u = np.maximum(f.z_bottom, boxes[:, 0, 2])  # lowest height a beam can meet a box at
        box_top = boxes[:, 1, 2]
        for key in ("node_tests", "nodes_outside", "nodes_inside", "node_box_hits", "node_box_misses",
                    "nodes_no_receiver", "nodes_decided", "leaves_tested"):
            stats[key] = 0
        nodes = np.flatnonzero(f.levels[0][1] > 0)
        open_planes = np.ones((len(nodes), count_k), dtype=bool)
        state = np.full((len(nodes), count_b), OPEN, dtype=np.int8)
        decided = []  # (level, nodes, hit mask) of nodes drawn whole
        leaves = None
        for level in range(self.depth + 1):
            b = f.levels[level][0][nodes]
            stats["node_tests"] += len(nodes)
            undecided = state == OPEN
            miss, hit = _node_box_tests(b, boxes, box_u, f.z_top, f.z_bottom, f.eps)
            state[undecided & miss] = MISS
            state[undecided & hit] = HIT
            stats["node_box_misses"] += int((undecided & miss).sum())
            stats["node_box_hits"] += int((undecided & hit).sum())
            reach = state != MISS
            no_receiver = ~reach.any(axis=1)
            stats["nodes_no_receiver"] += int(no_receiver.sum())
            culled = np.zeros(len(nodes), dtype=bool)
            if count_k:
                # The piece of the parent beam over the heights its beams may be drawn at.
                z_lo = np.where(reach, box_u, np.inf).min(axis=1)
                z_hi = np.minimum(b[:, ZMAX], np.where(reach, box_top, -np.inf).max(axis=1))
                z_lo[no_receiver] = z_hi[no_receiver] = f.z_bottom  # dropped below anyway
                was_open = open_planes.any(axis=1)
                fmin, fmax = _node_plane_range(b, planes, z_lo, z_hi, f.z_top, f.z_bottom)
                culled = (open_planes & (fmax < -margins)).any(axis=1) & ~no_receiver
                open_planes &= ~(fmin >= margins)
                stats["nodes_outside"] += int(culled.sum())
                stats["nodes_inside"] += int((was_open & ~open_planes.any(axis=1) & ~culled & ~no_receiver).sum())
            alive = ~culled & ~no_receiver
            done = alive & ~open_planes.any(axis=1) & ~(state == OPEN).any(axis=1)
            if done.any():
                decided.append((level, nodes[done], state[done] == HIT))
            rest = alive & ~done
            nodes, open_planes, state = nodes[rest], open_planes[rest], state[rest]
            if level == self.depth or len(nodes) == 0:
                leaves = (nodes, open_planes, state)
                break
            children = (4 * nodes[:, None] + np.arange(4)).ravel()
            keep = f.levels[level + 1][1][children] > 0
            nodes = children[keep]
            open_planes = np.repeat(open_planes, 4, axis=0)[keep]
            state = np.repeat(state, 4, axis=0)[keep]
        stats["nodes_decided"] = sum(len(n) for _, n, _ in decided)

        parts = [self._emit_decided(decided, box_u, box_top)]
        if len(leaves[0]):
            stats["leaves_tested"] = len(leaves[0])
            parts.append(self._test_leaf_beams(*leaves, planes, boxes, box_u, box_top, stats))
        rows = np.concatenate([p[0] for p in parts])
        return CullResult(rows, np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts]), stats)

    def _emit_decided(self, decided, box_u, box_top):
        """Rows and spans of the beams of nodes decided whole (hit set known per node)."""
        f = self._state
        if not decided:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
        starts = np.concatenate([f.levels[lv][2][n] for lv, n, _ in decided])
        counts = np.concatenate([f.levels[lv][1][n] for lv, n, _ in decided])
        hits = np.concatenate([h for _, _, h in decided])
        node_lo = np.where(hits, box_u, np.inf).min(axis=1)
        node_hi = np.where(hits, box_top, -np.inf).max(axis=1)
        owner, rank = expand_ranges(counts)
        rows = f.order[starts[owner] + rank]
        return rows, node_lo[owner], np.minimum(f.ztop[rows], node_hi[owner])

    def _test_leaf_beams(self, leaves, open_planes, state, planes, boxes, box_u, box_top, stats):
        """Beam-level tests of the open (leaf, box) and (leaf, plane) pairs, on the beams of
        those leaves only; the pairs decided for a whole leaf carry over to its beams."""
        f = self._state
        _, counts, starts = f.levels[self.depth]
        counts, starts = counts[leaves], starts[leaves]
        offsets = np.cumsum(counts) - counts  # first position of each leaf's beams below
        owner, rank = expand_ranges(counts)
        rows = f.order[starts[owner] + rank]
        hits = state == HIT
        z_lo = np.where(hits, box_u, np.inf).min(axis=1)[owner]
        z_hi = np.minimum(f.ztop[rows], np.where(hits, box_top, -np.inf).max(axis=1)[owner])

        def positions(leaf_mask):  # positions in ``rows`` of the beams of the masked leaves
            chosen = np.flatnonzero(leaf_mask)
            which, rank = expand_ranges(counts[chosen])
            return offsets[chosen][which] + rank

        for k, box in enumerate(boxes):
            idx = positions(state[:, k] == OPEN)
            stats["beam_box_tests"] += len(idx)
            if len(idx):
                hit, u, v = _box_test(*f.box_arrays(rows[idx]), f.z_bottom, box)
                h = idx[hit]
                z_lo[h] = np.minimum(z_lo[h], u)
                z_hi[h] = np.maximum(z_hi[h], v[hit])
        keep = z_lo <= z_hi
        for k, plane in enumerate(planes):
            idx = positions(open_planes[:, k])
            idx = idx[keep[idx]]
            stats["beam_plane_tests"] += len(idx)
            if len(idx):
                keep[idx[_piece_outside(f.piece(rows[idx], z_lo[idx], z_hi[idx]), plane)]] = False
        return rows[keep], z_lo[keep], z_hi[keep]


class _LeafSort:
    """Beams grouped by leaf, kept while the beams' leaves stay the same (cached per mesh).

    order: beam indices sorted by leaf; counts, starts: (leaves,) beams per leaf and the
    first of them in ``order``; run_starts: first beam of each run of consecutive beams in
    one leaf; run_order, run_leaf_starts: the runs sorted by leaf, and each filled leaf's
    first run in that order; filled: (leaves,) leaves with beams.
    """

    def __init__(self, key, leaf_count):
        self.key = key
        self.order = np.argsort(key, kind="stable")
        self.counts = np.bincount(key, minlength=leaf_count)
        self.starts = np.cumsum(self.counts) - self.counts
        self.filled = self.counts > 0
        self.run_starts = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
        run_leaf = key[self.run_starts]
        self.run_order = np.argsort(run_leaf, kind="stable")
        run_counts = np.bincount(run_leaf, minlength=leaf_count)
        self.run_leaf_starts = (np.cumsum(run_counts) - run_counts)[self.filled]


class _BoundsState:
    """What ``update`` computes for one beam set: beam bounding points (beam order, one row per corner: (3, M)) and
    the levels' node bounds."""

    def __init__(self, beams, z_bottom, previous=None):
        """``previous``: the state this one replaces; its arrays are reused when the beam
        count is the same (fresh allocations of this size cost page faults every frame)."""
        self.count = m = len(beams)
        self.z_bottom = z_bottom
        reuse = previous is not None and previous.count == m
        buf = (lambda name: getattr(previous, name)) if reuse else (lambda name: np.empty((3, m)))
        pz = np.asarray(beams.top[:, :, 2], dtype=np.float64).T  # (corner, M)
        offset = beams.offset.transpose(2, 1, 0)  # (xy, corner, M): q_i(z) = o_i + z·s_i
        slope = beams.slope.transpose(2, 1, 0)
        self.ztop = previous.ztop if reuse else np.empty(m)
        if m:
            np.maximum(np.maximum(pz[0], pz[1], out=self.ztop), pz[2], out=self.ztop)
        self.z_top = float(self.ztop.max()) if m else z_bottom
        rise = self.z_top - z_bottom
        self.gx, self.gy = buf("gx"), buf("gy")  # dx/dz, dy/dz of each corner's ray (3, M)
        self.qbx, self.qby = buf("qbx"), buf("qby")  # q_i(z_bottom) (3, M)
        self.qtx, self.qty = buf("qtx"), buf("qty")  # q_i(Z) (3, M)
        for g, qb, qt, axis in ((self.gx, self.qbx, self.qtx, 0), (self.gy, self.qby, self.qty, 1)):
            np.copyto(g, slope[axis])
            np.multiply(slope[axis], z_bottom, out=qb)
            np.add(offset[axis], qb, out=qb)
            np.multiply(g, rise, out=qt)
            np.add(qb, qt, out=qt)
        self.per_beam = previous.per_beam if reuse and previous.per_beam is not None else None
        self.levels = []
        self.order = self.leaf = None
        self.eps = self.scale = 0.0

    def outside(self, plane, margin):
        """(M,) beams whose six bounding points are all more than ``margin`` outside ``plane``."""
        a, b, c, d = plane
        e_top, e_bottom = c * self.z_top + d, c * self.z_bottom + d
        top = _max3(a * self.qtx + b * self.qty + e_top)
        bottom = _max3(a * self.qbx + b * self.qby + e_bottom)
        return np.maximum(top, bottom) < -margin

    def piece(self, rows, z_lo, z_hi):
        """Corners of the pieces of beams ``rows`` between heights z_lo and z_hi (n,)."""
        return _piece(*self.box_arrays(rows)[:4], z_lo, z_hi, self.z_bottom)

    def box_arrays(self, rows):
        if rows is None:
            return self.qbx, self.qby, self.gx, self.gy, self.ztop
        take = lambda a: np.take(a, rows, axis=-1)  # noqa: E731 (faster than a[:, rows])
        return take(self.qbx), take(self.qby), take(self.gx), take(self.gy), take(self.ztop)


def _piece(qbx, qby, gx, gy, z_lo, z_hi, z_bottom):
    """Corners of beam pieces between heights z_lo and z_hi (n,): x, y (3, n) at z_lo, then
    at z_hi, and the two heights."""
    rise_lo, rise_hi = z_lo - z_bottom, z_hi - z_bottom
    return (qbx + gx * rise_lo, qby + gy * rise_lo, qbx + gx * rise_hi, qby + gy * rise_hi, z_lo, z_hi)


def _piece_outside(piece, plane):
    """(n,) pieces (``_BoundsState.piece``) with all six corners outside ``plane``."""
    x_lo, y_lo, x_hi, y_hi, z_lo, z_hi = piece
    a, b, c, d = plane
    low = _max3(a * x_lo + b * y_lo) + (c * z_lo + d)
    high = _max3(a * x_hi + b * y_hi) + (c * z_hi + d)
    return np.maximum(low, high) < 0.0


def _max3(x):
    """Elementwise max over the first axis of a (3, n) array (faster than .max(axis=0))."""
    return np.maximum(np.maximum(x[0], x[1]), x[2])


def _min3(x):
    return np.minimum(np.minimum(x[0], x[1]), x[2])


def _box_test(qbx, qby, gx, gy, ztop, z_bottom, box):
    """Beam-level box test: (hit (n,), u, v (n,)) where [u, v] is the box's height range
    clipped to [z_bottom, beam top], and hit when the xy bounding box of the beam's
    cross-sections over it overlaps the box's xy (so the exact test may light a point).
    qbx, qby, gx, gy: (3, n) per corner."""
    (x0, y0, z0), (x1, y1, z1) = box
    u = max(z_bottom, z0)
    v = np.minimum(ztop, z1)
    du = u - z_bottom
    dv = v - z_bottom
    hit = u <= v
    for q, g, lo, hi in ((qbx, gx, x0, x1), (qby, gy, y0, y1)):
        at_u = q + g * du
        at_v = q + g * dv
        hit &= np.minimum(_min3(at_u), _min3(at_v)) <= hi
        hit &= np.maximum(_max3(at_u), _max3(at_v)) >= lo
    return hit, u, v


def beams_meeting_box(beams, box, pad=0.0):
    """(M,) the beams that may light a point of ``box`` (2, 3) grown by ``pad`` (m): the
    per-beam box test of ``cull_and_clamp`` (``_box_test``) over the box's height range,
    without a hierarchy (for a single box, e.g. a set of receiver points)."""
    box = np.array(box, dtype=np.float64).reshape(2, 3)
    box[0] -= pad
    box[1] += pad
    if not len(beams):
        return np.zeros(0, dtype=bool)
    z_bottom = float(box[0, 2])
    offset = beams.offset.transpose(2, 1, 0)  # (xy, corner, M)
    slope = beams.slope.transpose(2, 1, 0)
    qb = offset + slope * z_bottom
    ztop = beams.top[:, :, 2].max(axis=1)
    hit, _, _ = _box_test(qb[0], qb[1], slope[0], slope[1], ztop, z_bottom, box)
    return hit


def _node_plane_range(b, planes, z_lo, z_hi, z_top, z_bottom):
    """(min, max) (A, K) of every plane's value over each parent beam's piece between the
    heights z_lo and z_hi (A,): the corners of its cross-section rectangles there."""
    a, bb, c, d = (planes[:, i][None, :] for i in range(4))
    pos_a, pos_b = a >= 0.0, bb >= 0.0
    rise = z_top - z_bottom
    f_min = f_max = None
    for z in (z_lo, z_hi):
        s = ((z - z_bottom) / rise)[:, None]
        x_lo = b[:, BLX][:, None] + (b[:, TLX] - b[:, BLX])[:, None] * s
        x_hi = b[:, BHX][:, None] + (b[:, THX] - b[:, BHX])[:, None] * s
        y_lo = b[:, BLY][:, None] + (b[:, TLY] - b[:, BLY])[:, None] * s
        y_hi = b[:, BHY][:, None] + (b[:, THY] - b[:, BHY])[:, None] * s
        e = c * z[:, None] + d
        hi = a * np.where(pos_a, x_hi, x_lo) + bb * np.where(pos_b, y_hi, y_lo) + e
        lo = a * np.where(pos_a, x_lo, x_hi) + bb * np.where(pos_b, y_lo, y_hi) + e
        f_min = lo if f_min is None else np.minimum(f_min, lo)
        f_max = hi if f_max is None else np.maximum(f_max, hi)
    return f_min, f_max


def _plane_margins(planes, scale):
    """(K,) margin of node-level plane decisions: ``MARGIN`` × the plane's value scale."""
    return MARGIN * (np.abs(planes[:, :3]).sum(axis=1) * scale + np.abs(planes[:, 3]))


def _node_box_tests(b, boxes, box_u, z_top, z_bottom, eps):
    """(miss, hit) (A, B) node-level decisions that hold for every beam under the node.

    The parent beam's cross-section at s = (z − z_bottom)/(Z − z_bottom) is the rectangle
    bottom + s·(top − bottom), linear in s, so its extremes over a height range are at the
    range's ends. miss: the parent beam's slab over the box's height range misses the box's
    xy. hit: the beam-level test's four overlap conditions (least x ≤ box's greatest x, …)
    each hold for the whole rectangle at one of the heights U or V_each that every beam under
    the node reaches (at the same height for all four: the parent beam is inside the box
    there, the paper's case; a wall, a box of zero thickness, is hit at two different
    heights). Both keep a margin ``eps`` (m) against rounding.
    """
    rise = z_top - z_bottom
    s_u = ((box_u - z_bottom) / rise)[None, :]  # (1, B): the box's lowest useful height
    v_all = np.minimum(b[:, ZMAX][:, None], boxes[None, :, 1, 2])  # (A, B) up to the highest beam top
    v_each = np.minimum(b[:, ZMIN][:, None], boxes[None, :, 1, 2])  # up to the lowest beam top
    s_v = (v_all - z_bottom) / rise
    s_each = (v_each - z_bottom) / rise
    miss = box_u[None, :] > v_all
    hit = box_u[None, :] <= v_each
    for tl, th, bl, bh, axis in ((TLX, THX, BLX, BHX, 0), (TLY, THY, BLY, BHY, 1)):
        low, high = boxes[None, :, 0, axis], boxes[None, :, 1, axis]
        bottom_lo, bottom_hi = b[:, bl][:, None], b[:, bh][:, None]
        grow_lo, grow_hi = b[:, tl][:, None] - bottom_lo, b[:, th][:, None] - bottom_hi
        lo_u, hi_u = bottom_lo + grow_lo * s_u, bottom_hi + grow_hi * s_u
        lo_v, hi_v = bottom_lo + grow_lo * s_v, bottom_hi + grow_hi * s_v
        miss |= (np.minimum(lo_u, lo_v) > high + eps) | (np.maximum(hi_u, hi_v) < low - eps)
        lo_e, hi_e = bottom_lo + grow_lo * s_each, bottom_hi + grow_hi * s_each
        hit &= (np.maximum(lo_u, lo_e) >= low + eps) & (np.minimum(hi_u, hi_e) <= high - eps)
    return miss, hit & ~miss


def _morton(ix, iy, bits):
    """Z-order code of cells (ix, iy) < 2**bits: x bits at even positions, y bits at odd."""
    code = np.zeros(np.shape(ix), dtype=np.int64)
    for bit in range(bits):
        code |= ((ix >> bit) & 1) << (2 * bit)
        code |= ((iy >> bit) & 1) << (2 * bit + 1)
    return code

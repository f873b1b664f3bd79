"""Exact area coverage of weighted polygons on a texel grid, vectorised.

Polygons are (n, K, 2) vertex arrays in texel units (texel (i, j) is the unit square
[i, i+1] × [j, j+1]); a polygon with fewer than K corners repeats a vertex (a zero-length
edge changes nothing). ``CoverageAccumulator`` adds Σ wₚ·|polygonₚ ∩ texel| over many
polygons into one buffer with the signed-area technique of font rasterisers
(stb_truetype, font-rs): every edge, split where it crosses texel rows and columns, adds
(area, cover) to the cells it passes; one cumulative sum per row then gives each texel
the signed area of every polygon inside it. The work is linear in edge–cell crossings;
no polygon is ever clipped against a texel.
"""

import numpy as np

from ..ranges import chunks_by_weight, expand_ranges

EDGE_CHUNK = 49_152  # polygon edges per pass of ``CoverageAccumulator.add`` (measured: a 16 384-pair deposit in one)
DENSE = 8  # rows (columns) an edge (row piece) may span and still be split by the dense per-count path


def fold(op, a):
    """``op`` (a binary ufunc such as np.minimum) reduced over axis 1 of ``a`` (n, K, ...) by K
    whole-array calls: much faster than ``op.reduce(a, axis=1)`` for the few corners here."""
    out = a[:, 0]
    for k in range(1, a.shape[1]):
        out = op(out, a[:, k])
    return out


def clip_polygons(points, values):
    """Clip polygons to the half-planes where a linear function is ≥ 0 (Sutherland–Hodgman).

    points: (n, K, D) corners (any D coordinates that the function is linear in, e.g.
    barycentrics or texel positions); values: (n, K) the function at each corner.
    Returns (n, K', D) corners with K' the most any polygon kept (at least 1); polygons
    with fewer repeat their last corner, empty ones collapse to one point. Every edge that
    changes side gets its crossing; the division is by a difference of strictly opposite
    signs, so it never divides by zero.
    """
    points = np.asarray(points, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    n, k, dim = points.shape
    nxt = np.roll(np.arange(k), -1)
    p0, p1 = points, points[:, nxt]
    v0, v1 = values, values[:, nxt]
    in0, in1 = v0 >= 0.0, v1 >= 0.0
    crosses = in0 != in1
    denom = np.where(crosses, v0 - v1, 1.0)
    t = np.where(crosses, v0 / denom, 0.0)
    crossing = p0 + t[..., None] * (p1 - p0)
    # Each edge emits its start corner (if inside), then its crossing (if any).
    out = np.stack([p0, crossing], axis=2).reshape(n, 2 * k, dim)
    keep = np.stack([in0, crosses], axis=2).reshape(n, 2 * k)
    return compact_polygons(out, keep)


def compact_polygons(points, keep):
    """Move the kept corners (n, K, D) of each row to the front, in order, and pad with
    the last kept one (or the row's first corner where none is kept); trims K to the most kept."""
    count = keep.sum(axis=1)
    width = max(int(count.max(initial=0)), 1)
    order = np.argsort(~keep, axis=1, kind="stable")[:, :width]
    slot = np.minimum(np.arange(width)[None, :], np.maximum(count, 1)[:, None] - 1)
    return np.take_along_axis(points, np.take_along_axis(order, slot, axis=1)[..., None], axis=1)


def polygon_areas(points):
    """Signed areas (n,) of polygons (n, K, 2), positive counter-clockwise; corners are
    taken relative to the first so that small polygons far from the origin keep their digits."""
    rel = points - points[:, :1]
    x, y = rel[..., 0], rel[..., 1]
    return 0.5 * fold(np.add, x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y)


class CoverageAccumulator:
    """Σ w·(signed area of polygon ∩ texel) over added polygons, on a W×H grid.

    ``add(polygons, weights)`` takes (n, K, 2) corners in texel units; a counter-clockwise
    polygon of weight w adds +w per unit area it covers (a clockwise one −w, so a signed
    density w = Φ/signed area is positive either way). ``add_points`` puts weights at single
    points (collapsed footprints). ``result()`` is the (H·W,) sum, row j = y ∈ [j, j+1].
    Parts outside the grid are dropped exactly.
    """

    def __init__(self, width, height, budget=2_000_000):
        self.width, self.height = int(width), int(height)
        self.budget = int(budget)
        self.stride = self.width + 2  # cells 0..W, plus the right neighbour of cell W
        self.acc = np.zeros(self.height * self.stride)
        self.direct = np.zeros(self.height * self.width)

    def add(self, polygons, weights):
        polygons = np.asarray(polygons, dtype=np.float64)
        weights = np.asarray(weights, dtype=np.float64)
        count, corners = polygons.shape[:2]
        nxt = np.roll(np.arange(corners), -1)
        step = max(1, EDGE_CHUNK // corners)
        for first in range(0, count, step):  # chunks whose temporaries stay in the cache
            part = polygons[first:first + step]
            start, end = part.reshape(-1, 2), part[:, nxt].reshape(-1, 2)
            w = np.repeat(np.broadcast_to(weights, len(polygons))[first:first + step], corners)
            moving = (start[:, 1] != end[:, 1]) & (w != 0.0)  # edges along a row add no cover
            self._add_edges(start[moving], end[moving], w[moving])

    def add_mesh(self, polygons, weights, ids):
        """``add`` for polygons (n, K, 2) that share edges, as footprints of beams from one water
        mesh do: ids (n, K) integers naming their corners. An edge met in several polygons
        between corners of the same two ids and at bitwise the same two points is added once
        with the sum of their weights, signed by its direction in each (its cover is linear
        in the weight and changes sign with the direction): the same sum regrouped, about half
        the edges of a mesh. Edges whose points differ are added apart."""
        polygons = np.asarray(polygons, dtype=np.float64)
        count, corners = polygons.shape[:2]
        if count < 2:
            return self.add(polygons, weights)
        weights = np.broadcast_to(np.asarray(weights, dtype=np.float64), count)
        ids = np.asarray(ids, dtype=np.int64).reshape(count, corners)
        nxt = np.roll(np.arange(corners), -1)
        step = max(1, EDGE_CHUNK // corners)
        for first in range(0, count, step):
            part, w = polygons[first:first + step], weights[first:first + step]
            a, b = ids[first:first + step].ravel(), ids[first:first + step, nxt].ravel()
            start, end = part.reshape(-1, 2), part[:, nxt].reshape(-1, 2)
            w = np.repeat(w, corners)
            moving = (start[:, 1] != end[:, 1]) & (w != 0.0) & (a != b)
            forward = a < b
            start, end = np.where(forward[:, None], start, end), np.where(forward[:, None], end, start)
            w = np.where(forward, w, -w)
            key = np.minimum(a, b) * (int(ids.max(initial=0)) + 1) + np.maximum(a, b)
            live = np.flatnonzero(moving)
            _, head, group = np.unique(key[live], return_index=True, return_inverse=True)
            same = np.all((start[live] == start[live[head]][group]) & (end[live] == end[live[head]][group]), axis=1)
            shared = np.bincount(group[same], weights=w[live[same]], minlength=len(head))
            head = live[head[shared != 0.0]]
            shared = shared[shared != 0.0]
            apart = live[~same]
            self._add_edges(np.concatenate([start[head], start[apart]]), np.concatenate([end[head], end[apart]]),
                            np.concatenate([shared, w[apart]]))
            alone = ~moving & (start[:, 1] != end[:, 1]) & (w != 0.0)  # degenerate ids (a == b): as ``add``
            if alone.any():
                self._add_edges(start[alone], end[alone], w[alone])

    def add_points(self, points, weights):
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        weights = np.asarray(weights, dtype=np.float64).reshape(-1)
        ix, iy = np.floor(points[:, 0]), np.floor(points[:, 1])
        inside = (ix >= 0) & (ix < self.width) & (iy >= 0) & (iy < self.height) & (weights != 0.0)
        index = iy[inside].astype(np.int64) * self.width + ix[inside].astype(np.int64)
        self.direct += np.bincount(index, weights=weights[inside], minlength=len(self.direct))

    def add_cells(self, index, values):
        """Add ``values`` to the texels with flat indices ``index`` (j·W + i)."""
        self.direct += np.bincount(index, weights=values, minlength=len(self.direct))

    def absorb(self, other):
        """Add what ``other`` (the same kind and grid) accumulated: the sums of two halves of
        the polygons, regrouped (rounding of one addition per cell)."""
        self.acc += other.acc
        self.direct += other.direct

    def result(self):
        rows = self.acc.reshape(self.height, self.stride)
        return np.cumsum(rows, axis=1)[:, : self.width].ravel() + self.direct

    def _add_edges(self, start, end, w):
        """Edges (E, 2) → (E, 2) with weights (E,): split at texel rows into row pieces, each
        (lower end first) with its signed cover sign·w·Δy, then ``_row_pieces``.

        Edges crossing k ≤ ``DENSE`` rows are split together, k at a time, as (n, k + 1)
        arrays of row crossings (no index expansion); longer ones through ``expand_ranges``."""
        up = end[:, 1] > start[:, 1]
        low = np.where(up[:, None], start, end)
        high = np.where(up[:, None], end, start)
        lx, ly, hx, hy = low[:, 0], low[:, 1], high[:, 0], high[:, 1]
        sign = np.where(up, -w, w)  # an upward edge on the right of the area covers its left
        y0 = np.maximum(ly, 0.0)
        y1 = np.minimum(hy, float(self.height))
        live = y1 > y0
        if not live.all():
            live = np.flatnonzero(live)
            lx, ly, hx, sign, y0, y1, hy = (v[live] for v in (lx, ly, hx, sign, y0, y1, hy))
        if not len(y0):
            return
        slope = (hx - lx) / (hy - ly)  # dx/dy: hy > ly on every moving edge
        row0 = np.floor(y0)
        rows = (np.ceil(y1) - row0).astype(np.int64)
        parts = []
        for k, e in _count_groups(rows, DENSE):
            if k:
                ys = row0[e, None] + np.arange(k + 1.0)  # the row lines crossed, the ends clipped to the grid
                ys[:, 0], ys[:, k] = y0[e], y1[e]
                xs = lx[e, None] + (ys - ly[e, None]) * slope[e, None]
                parts.append(((row0[e, None] + np.arange(k)).ravel(), xs[:, :-1].ravel(), xs[:, 1:].ravel(),
                              (sign[e, None] * (ys[:, 1:] - ys[:, :-1])).ravel()))
                continue
            for a, b in chunks_by_weight(rows[e], self.budget):  # long edges, a budget of pieces at a time
                owner, rank = expand_ranges(rows[e[a:b]])
                s = e[a:b][owner]
                row = row0[s] + rank
                ya, yb = np.maximum(y0[s], row), np.minimum(y1[s], row + 1.0)
                self._row_pieces(row, lx[s] + (ya - ly[s]) * slope[s], lx[s] + (yb - ly[s]) * slope[s],
                                 sign[s] * (yb - ya))
        if parts:
            self._row_pieces(*(np.concatenate(p) if len(parts) > 1 else p[0] for p in zip(*parts)))

    def _row_pieces(self, row, xa, xb, value):
        """Straight segments xa → xb inside texel row ``row`` each, of signed cover ``value``:
        their (cell, value) terms into ``acc`` with one bincount.

        A segment's region on its right covers, in column c, Φ(c + 1) − Φ(c) of the row, with
        Φ(u) = value·∫₀¹ (u − x(t))⁺ dt (zero left of the segment, quadratic across it, linear
        right of it); ``acc`` (summed along the row by ``result``) takes its second differences,
        nonzero only from the segment's first column to one past its last: k + 1 terms for a
        segment over k columns. Column 0 takes Φ(1) − Φ(0) (the part of a segment left of the
        grid covers the whole row); the part right of it changes nothing. Computed in each
        segment's own frame (its first column at 0) so the digits stay those of a texel."""
        lo, hi = np.minimum(xa, xb), np.maximum(xa, xb)
        keep = lo < self.width
        if not keep.all():
            keep = np.flatnonzero(keep)
            row, lo, hi, value = row[keep], lo[keep], hi[keep], value[keep]
        first = np.maximum(np.floor(lo), 0.0)
        last = np.maximum(np.minimum(np.floor(hi) + 1.0, self.width + 1.0), first)
        terms = (last - first).astype(np.int64) + 1
        lo -= first
        hi -= first
        span = hi - lo
        inv = np.divide(0.5, span, out=np.zeros_like(span), where=span > 0.0)
        base = row.astype(np.int64) * self.stride + first.astype(np.int64)
        edge = first == 0.0
        index, values = [], []
        inside = lo >= 0.0
        alone = (terms == 2) & inside  # inside one column c: v·(1 − m) in c, v·m in c + 1, m the middle
        if alone.any():
            e = np.flatnonzero(alone)
            mid = 0.5 * (lo[e] + hi[e])
            v = value[e]
            index += [base[e], base[e] + 1]
            values += [v - v * mid, v * mid]
        pair = (terms == 3) & inside  # across one column line (hi − first < 2 when terms is 3 and lo ≥ 0):
        if pair.any():  # Φ at first + 1 is a = (1 − lo)²/(2·span), so the terms are a, 2 − m − 2a, m − 1 + a
            e = np.flatnonzero(pair)
            mid = 0.5 * (lo[e] + hi[e])
            a = (1.0 - lo[e]) ** 2 * inv[e]
            v = value[e]
            index += [base[e], base[e] + 1, base[e] + 2]
            values += [v * a, v * (2.0 - mid - 2.0 * a), v * (mid - 1.0 + a)]
        terms = np.where(alone | pair, -1, terms)  # done
        for k, e in _count_groups(terms, DENSE):
            if k:
                t = np.arange(-1.0, k + 1.0)  # u − first at the k + 2 points the differences need
                lo_e, hi_e = lo[e, None], hi[e, None]
                inside = np.minimum(np.maximum(t, lo_e), hi_e) - lo_e
                phi = inside * inside * inv[e, None] + np.maximum(t - hi_e, 0.0)
                phi[:, 0] = np.where(edge[e], phi[:, 1], phi[:, 0])
                index.append((base[e, None] + np.arange(k)).ravel())
                values.append((value[e, None] * (phi[:, 2:] - 2.0 * phi[:, 1:-1] + phi[:, :-2])).ravel())
                continue
            for a, b in chunks_by_weight(terms[e], self.budget):  # long pieces, a budget of terms at a time
                owner, rank = expand_ranges(terms[e[a:b]])
                s = e[a:b][owner]
                t = rank.astype(np.float64)
                phi = []
                for u in (t - 1.0, t, t + 1.0):
                    inside = np.minimum(np.maximum(u, lo[s]), hi[s]) - lo[s]
                    phi.append(inside * inside * inv[s] + np.maximum(u - hi[s], 0.0))
                phi[0] = np.where(edge[s] & (rank == 0), phi[1], phi[0])
                self.acc += np.bincount(base[s] + rank, weights=value[s] * (phi[2] - 2.0 * phi[1] + phi[0]),
                                        minlength=len(self.acc))
        if index:
            self.acc += np.bincount(np.concatenate(index), weights=np.concatenate(values), minlength=len(self.acc))


def _count_groups(counts, most):
    """(k, rows whose count is k) for each k = 1 … ``most`` present (a slice when every row has
    it), then (0, rows whose count exceeds ``most``) if any; rows counted below 1 are in none."""
    present = np.bincount(np.clip(counts, 0, most + 1), minlength=most + 2)  # counts < 1: in no group
    for k in range(1, most + 1):
        if present[k]:
            yield k, (slice(None) if present[k] == len(counts) else np.flatnonzero(counts == k))
    if present[most + 1]:
        yield 0, np.flatnonzero(counts > most)


def split_segments(start, end, width, height, budget=2_000_000):
    """Pieces of segments ``start`` → ``end`` ((n, 2) texel units) inside the W×H grid, one per
    texel each crosses. Yields (owner (m,), texel j·W + i (m,), piece start (m, 2), piece end
    (m, 2)) in chunks; parts outside the grid are dropped (Liang–Barsky clip first)."""
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    d = end - start
    t0, t1 = np.zeros(len(start)), np.ones(len(start))
    for axis, size in ((0, width), (1, height)):
        moving = d[:, axis] != 0.0
        ta = np.divide(-start[:, axis], d[:, axis], out=np.zeros_like(t0), where=moving)
        tb = np.divide(size - start[:, axis], d[:, axis], out=np.zeros_like(t0), where=moving)
        t0 = np.where(moving, np.maximum(t0, np.minimum(ta, tb)), t0)
        t1 = np.where(moving, np.minimum(t1, np.maximum(ta, tb)), t1)
        still_out = ~moving & ((start[:, axis] < 0.0) | (start[:, axis] > size))
        t1 = np.where(still_out, -1.0, t1)
    live = np.flatnonzero(t1 >= t0)
    a, b = start[live] + t0[live, None] * d[live], start[live] + t1[live, None] * d[live]
    up = b[:, 1] >= a[:, 1]
    lo, hi = np.where(up[:, None], a, b), np.where(up[:, None], b, a)  # y increasing
    row0 = np.minimum(np.floor(lo[:, 1]), height - 1).astype(np.int64)
    rows = np.maximum(np.ceil(hi[:, 1]).astype(np.int64) - row0, 1)
    for c0, c1 in chunks_by_weight(rows, budget):
        owner, row, pa, pb = _cut_at_grid(lo[c0:c1], hi[c0:c1], 1, row0[c0:c1], rows[c0:c1])
        e = c0 + owner
        flip = pa[:, 0] > pb[:, 0]  # x increasing (y follows)
        left, right = np.where(flip[:, None], pb, pa), np.where(flip[:, None], pa, pb)
        col0 = np.minimum(np.floor(left[:, 0]), width - 1).astype(np.int64)
        cols = np.maximum(np.ceil(right[:, 0]).astype(np.int64) - col0, 1)
        sub, col, qa, qb = _cut_at_grid(left, right, 0, col0, cols)
        yield live[e[sub]], row[sub] * width + col, qa, qb


def _cut_at_grid(lo, hi, axis, first, count):
    """Segments lo→hi (n, 2), increasing along ``axis``, cut at that axis's integer grid lines: the
    ``count`` cells from cell ``first`` of each. Returns (segment, cell, piece start, piece end)."""
    owner, rank = expand_ranges(count)
    cell = first[owner] + rank
    a, b = lo[owner], hi[owner]
    span = b[:, axis] - a[:, axis]
    start, stop = np.maximum(a[:, axis], cell), np.minimum(b[:, axis], cell + 1.0)
    fa = np.divide(start - a[:, axis], span, out=np.zeros_like(span), where=span > 0.0)
    fb = np.divide(stop - a[:, axis], span, out=np.ones_like(span), where=span > 0.0)
    return owner, cell, a + fa[:, None] * (b - a), a + fb[:, None] * (b - a)


class LinearCoverageAccumulator(CoverageAccumulator):
    """``CoverageAccumulator`` that also takes polygons of linear density:
    ``add_linear(polygons, density, w0, gx, gy)`` adds, per texel, the exact integral of
    density·(w0 + gx·X + gy·Y) over polygon ∩ texel (X, Y texel coordinates).

    Edges are split at texel rows and columns like ``add``; by Green's theorem a polygon is
    the signed sum of the regions right of its edges (−Δy for an edge going up), so each edge
    piece adds to its own texel the exact area and first moments of its region there, and to
    the texels right of it (one cumulative sum per row) its full strip: area Δy, moments
    Δy·(i + ½) and Δy·ȳ. Polygons are first clipped to the grid where they leave it."""

    def __init__(self, width, height, budget=2_000_000):
        super().__init__(width, height, budget)
        self.acc_x = np.zeros(self.height * self.stride)  # carried Δy·gx, times the texel's x centre
        self.linear = False

    def absorb(self, other):
        super().absorb(other)
        self.acc_x += other.acc_x
        self.linear |= other.linear

    def add_linear(self, polygons, density, w0, gx, gy):
        polygons = np.asarray(polygons, dtype=np.float64)
        if not len(polygons):
            return
        self.linear = True
        lo, hi = fold(np.minimum, polygons), fold(np.maximum, polygons)
        out = np.any(lo < 0.0, axis=1) | (hi[:, 0] > self.width) | (hi[:, 1] > self.height)
        if out.any():
            part = polygons[out]
            for axis, size in ((0, self.width), (1, self.height)):
                part = clip_polygons(part, part[..., axis])
                part = clip_polygons(part, size - part[..., axis])
            if part.shape[1] > polygons.shape[1]:
                pad = np.repeat(polygons[:, -1:], part.shape[1] - polygons.shape[1], axis=1)
                polygons = np.concatenate([polygons, pad], axis=1)
            polygons = polygons.copy()
            polygons[out] = np.concatenate([part, np.repeat(part[:, -1:], polygons.shape[1] - part.shape[1], axis=1)],
                                           axis=1)
        k = polygons.shape[1]
        start, end = polygons, polygons[:, np.roll(np.arange(k), -1)]
        coefficients = np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in
                                                      (density * w0, density * gx, density * gy))), axis=1)
        moving = start[..., 1] != end[..., 1]
        owner = np.broadcast_to(np.arange(len(polygons))[:, None], moving.shape)[moving]
        self._linear_edges(start[moving], end[moving], coefficients[owner])

    def _linear_edges(self, a, b, coefficient):
        """Edges a → b (E, 2) inside the grid with (ρ·w0, ρ·gx, ρ·gy) (E, 3): split at rows."""
        lo_y, hi_y = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
        row0 = np.clip(np.floor(lo_y), 0, self.height - 1).astype(np.int64)  # clipped corners may round past 0
        rows = np.maximum(np.ceil(hi_y).astype(np.int64) - row0, 1)
        for c0, c1 in chunks_by_weight(rows, self.budget):
            owner, rank = expand_ranges(rows[c0:c1])
            e = c0 + owner
            row = row0[e] + rank
            ya, yb = a[e, 1], b[e, 1]
            span = yb - ya
            # the piece of the edge in this row, in the edge's own direction
            t0 = np.clip((np.clip(np.where(span > 0, row, row + 1.0), lo_y[e], hi_y[e]) - ya) / span, 0.0, 1.0)
            t1 = np.clip((np.clip(np.where(span > 0, row + 1.0, row), lo_y[e], hi_y[e]) - ya) / span, 0.0, 1.0)
            low, high = rank == 0, rank == rows[e] - 1  # the edge's own ends are its start and end
            first, last = np.where(span > 0, low, high), np.where(span > 0, high, low)
            t0, t1 = np.where(first, 0.0, t0), np.where(last, 1.0, t1)  # (rows clamped into the grid)
            pa = a[e] + t0[:, None] * (b[e] - a[e])
            pb = a[e] + t1[:, None] * (b[e] - a[e])
            self._linear_row_pieces(row, pa, pb, coefficient[e])

    def _linear_row_pieces(self, row, a, b, coefficient):
        """Edge pieces a → b (n, 2) inside texel row ``row``: split at columns, then add the terms."""
        lo_x, hi_x = np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0])
        col0 = np.clip(np.floor(lo_x), 0, self.width - 1).astype(np.int64)
        cols = np.maximum(np.ceil(hi_x).astype(np.int64) - col0, 1)
        for c0, c1 in chunks_by_weight(cols, self.budget):
            owner, rank = expand_ranges(cols[c0:c1])
            e = c0 + owner
            col = col0[e] + rank
            xa, xb = a[e, 0], b[e, 0]
            span = xb - xa
            sloped = span != 0.0
            left = np.where(span > 0, col, col + 1.0)
            right = np.where(span > 0, col + 1.0, col)
            safe = np.where(sloped, span, 1.0)
            t0 = np.where(sloped, np.clip((np.clip(left, lo_x[e], hi_x[e]) - xa) / safe, 0.0, 1.0), 0.0)
            t1 = np.where(sloped, np.clip((np.clip(right, lo_x[e], hi_x[e]) - xa) / safe, 0.0, 1.0), 1.0)
            low, high = rank == 0, rank == cols[e] - 1
            first, last = np.where(span >= 0, low, high), np.where(span >= 0, high, low)
            t0, t1 = np.where(first, 0.0, t0), np.where(last, 1.0, t1)
            pa = a[e] + t0[:, None] * (b[e] - a[e])
            pb = a[e] + t1[:, None] * (b[e] - a[e])
            self._linear_terms(row[e], col, pa, pb, coefficient[e])

    def _linear_terms(self, row, col, a, b, coefficient):
        (xa, ya), (xb, yb) = a.T, b.T
        d = ya - yb  # the region right of the piece, signed (−Δy)
        u = col + 1.0
        area = d * (u - 0.5 * (xa + xb))
        moment_x = 0.5 * d * (u * u - (xa * xa + xa * xb + xb * xb) / 3.0)
        moment_y = d * (0.5 * u * (ya + yb) - (2.0 * xa * ya + xa * yb + xb * ya + 2.0 * xb * yb) / 6.0)
        c0, cx, cy = coefficient.T
        self.direct += np.bincount(row * self.width + col, weights=c0 * area + cx * moment_x + cy * moment_y,
                                   minlength=len(self.direct))
        carry = row * self.stride + col + 1
        self.acc += np.bincount(carry, weights=d * (c0 + cy * 0.5 * (ya + yb)), minlength=len(self.acc))
        self.acc_x += np.bincount(carry, weights=d * cx, minlength=len(self.acc_x))

    def result(self):
        if not self.linear:
            return super().result()
        centre = np.arange(self.width) + 0.5
        carried = np.cumsum(self.acc_x.reshape(self.height, self.stride), axis=1)[:, : self.width] * centre
        return super().result() + carried.ravel()

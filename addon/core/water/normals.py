"""Water vertex normals estimated to higher order than Blender's (numpy only).

Blender's smooth vertex normals (face normals weighted by corner angle, reproduced by
``mesh.vertex_normals``) are second-order accurate only on symmetric meshes; on irregular
triangulations and at boundaries their angle error falls like h or slower (h the edge
length). The beams' refracted directions come from these normals, so their error is a
dominant error of the caustics.

``smooth_normals`` fits, per vertex, a weighted least-squares polynomial height function
through the vertex to its k-ring neighbours and takes the normal of the fitted surface at
the vertex. The fit is made over the water plane (z = h(x, y) in the water frame, +z up),
so it is exact for any quadratic (degree 2) or cubic (degree 3) height field, and in the
tangent frame of the base normal where the surface is steeper than ``HEIGHT_FIELD_ANGLE``.
Measured angle errors on sine-wave height fields (tests/test_normals.py): Blender O(h²) on
regular grids but O(h^0.5–1) on irregular ones and O(h) at boundaries; cubic fits O(h⁴) on
regular grids and O(h³) on irregular ones, quadric fits O(h²) everywhere.

Per vertex the method falls back from cubic to quadric to the base normal where a fit is
not trusted: too few distinct neighbours, a near-singular system (1-norm condition number
of the Jacobi-scaled normal equations above ``MAX_CONDITION``), a cubic on a boundary
vertex (one-sided rings extrapolate badly), a ring that folds (a neighbour's base normal
more than ``FOLD_ANGLE`` from the vertex's), or a fitted normal more than
``MAX_CORRECTION`` from the base normal. Vertices at the same position (split edges) are
welded for the fit and share its normal, unless their base normals differ by more than
``FOLD_ANGLE`` (a real crease: they keep theirs).
"""

from dataclasses import dataclass

import numpy as np

from ..light.beams import canonical_vertex_ids
from ..mesh import vertex_normals
from ..ranges import chunks_by_weight, expand_ranges

BLENDER, QUADRIC, CUBIC = "blender", "quadric", "cubic"
METHODS = (BLENDER, QUADRIC, CUBIC)

HEIGHT_FIELD_ANGLE = np.radians(60.0)  # base normals within this of +z: fit z = h(x, y)
FOLD_ANGLE = np.radians(60.0)  # a ring neighbour's normal this far from the vertex's: a fold or crease
MAX_CORRECTION = np.radians(30.0)  # a fitted normal this far from the base normal: rejected
MAX_CONDITION = 1e7  # 1-norm condition number of the scaled normal equations
MIN_NEIGHBOURS = {2: 7, 3: 12}  # distinct ring neighbours needed per fit degree
WEIGHT_WIDTH = 0.5  # Gaussian weight width, in units of the ring's RMS radius
RIDGE = 1e-12  # relative ridge on the scaled normal equations
PAIR_BUDGET = 1 << 17  # (vertex, neighbour) pairs handled at once (memory bound)
STENCIL_CACHE_BYTES = 256 << 20  # the most a water topology's cached stencils may hold
STENCIL_BYTES_PER_NEIGHBOUR = 8 + 1 + 2 * (16 + 1)  # padded ring id, slot mask, two degrees' stencils

_UP = np.array([0.0, 0.0, 1.0])


def estimate_normals(vertices, triangles, method=CUBIC, base_normals=None, cache=None):
    """Unit vertex normals (V, 3) by ``method`` (one of ``METHODS``, the UI's switch).

    ``blender``: corner-angle weighted face normals (or ``base_normals`` when given, e.g.
    from Blender's own evaluated normals); ``quadric``/``cubic``: ``smooth_normals`` of
    that degree starting from them.
    """
    if method not in METHODS:
        raise ValueError(f"unknown normals method {method!r}; expected one of {METHODS}")
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if base_normals is None:
        base_normals = vertex_normals(vertices, triangles)
    if method == BLENDER:
        return np.asarray(base_normals, dtype=np.float64)
    return smooth_normals(vertices, triangles, base_normals, degree=3 if method == CUBIC else 2, cache=cache)


def smooth_normals(vertices, triangles, base_normals=None, rings=2, degree=3, cache=None):
    """Vertex normals (V, 3) of local least-squares height fits over each vertex's ``rings``-ring.

    vertices (V, 3) m, triangles (T, 3) vertex indices (any triangulation, boundaries,
    duplicates and degenerate triangles allowed), base_normals (V, 3) unit normals that
    orient the fit and are kept where it is not trusted (Blender's by default).
    degree 3 fits z = ax + by + cx² + dxy + ey² + (cubic terms), falling back to degree 2
    per vertex, then to the base normal (see the module docstring). The fitted surface
    passes through the vertex (no constant term). Results point to the same side as the
    base normals.
    """
    if degree not in MIN_NEIGHBOURS:
        raise ValueError("smooth_normals fits degree 2 or 3")
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    count = len(vertices)
    given = vertex_normals(vertices, triangles) if base_normals is None else np.asarray(base_normals, np.float64)
    base = _unit(given, fallback=_UP)
    unit = np.all(np.isfinite(given), axis=1) & (np.abs(np.sum(given * given, axis=1) - 1.0) < 1e-12)
    base[unit] = given[unit]  # kept bit for bit where they are unit already
    if count == 0:
        return base.copy()

    finite = np.all(np.isfinite(vertices), axis=1)
    rep = canonical_vertex_ids(np.where(finite[:, None], vertices, 0.0), np.zeros_like(vertices))
    rep[~finite] = np.flatnonzero(~finite)
    welded = rep[triangles]
    welded = welded[np.all(finite[welded], axis=1)]
    group_normal = _unit(_sum_by(rep, base, count), fallback=_UP)  # mean normal of each welded position

    axis = np.where((group_normal @ _UP >= np.cos(HEIGHT_FIELD_ANGLE))[:, None], _UP, group_normal)
    if cache is None:
        indptr, ring, boundary = _rings_for_fit(welded, count, rings, degree)
        fitted, ok = _fit_gradients(vertices, indptr, ring, axis, group_normal, boundary, degree)
    else:
        topology = cache.get(welded, count, rings, degree)
        fitted, ok = _fit_gradients(vertices, topology.indptr, topology.ring, axis, group_normal, topology.boundary,
                                    degree, topology.stencils)

    result = base.copy()
    own = fitted[rep]  # each copy takes its welded position's fit ...
    crease = np.sum(base * group_normal[rep], axis=1) < np.cos(0.5 * FOLD_ANGLE)  # ... unless split by a crease
    correction_ok = np.sum(own * base, axis=1) >= np.cos(MAX_CORRECTION)
    use = ok[rep] & ~crease & correction_ok
    result[use] = own[use]
    return result


def vertex_normals_from_corners(triangles, corner_normals, vertex_count=None):
    """Per-vertex unit normals (V, 3) from per-corner normals (T, 3, 3).

    Blender's evaluated ``corner_normals`` (what Cycles shades with, custom split normals
    included), gathered per triangle corner. A vertex whose corners agree gets that normal
    exactly; where they differ (sharp edges, flat shading) it gets their normalised mean.
    Vertices used by no corner, or whose corners cancel, get (0, 0, 1).
    """
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    corner_normals = np.asarray(corner_normals, dtype=np.float64).reshape(-1, 3, 3)
    count = int(triangles.max()) + 1 if vertex_count is None and triangles.size else int(vertex_count or 0)
    flat_ids = triangles.ravel()
    flat_normals = corner_normals.reshape(-1, 3)
    summed = _sum_by(flat_ids, flat_normals, count)
    corners = np.bincount(flat_ids, minlength=count)
    result = _unit(summed, fallback=_UP)
    # Where every corner holds the same normal, return it bit for bit (no renormalisation).
    first = np.full(count, -1, dtype=np.int64)
    first[flat_ids[::-1]] = np.arange(len(flat_ids))[::-1]
    same = np.ones(count, dtype=bool)
    has = first >= 0
    differs = np.any(flat_normals != flat_normals[first[flat_ids]], axis=1)
    same[flat_ids[differs]] = False
    exact = has & same & (corners > 0)
    result[exact] = flat_normals[first[exact]]
    return result


def vertex_rings(triangles, vertex_count, rings=2):
    """The ``rings``-ring neighbourhood of every vertex as CSR (indptr (V+1,), neighbours (nnz,)).

    Neighbours of vertex v are ``neighbours[indptr[v]:indptr[v+1]]``, sorted, without v
    and without repeats; edges come from the triangles (degenerate ones included).
    """
    one_ptr, one_dst = _one_ring(triangles, vertex_count)
    indptr, neighbours = one_ptr, one_dst
    for _ in range(int(rings) - 1):
        indptr, neighbours = _grow_ring(indptr, neighbours, one_ptr, one_dst, np.arange(vertex_count))
    return indptr, neighbours


def _one_ring(triangles, vertex_count):
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    edges = edges[edges[:, 0] != edges[:, 1]]
    key = _sorted_unique(np.concatenate([edges[:, 0] * vertex_count + edges[:, 1],
                                         edges[:, 1] * vertex_count + edges[:, 0]]))
    return _indptr(key // vertex_count, vertex_count), key % vertex_count


def _widen_rings(indptr, neighbours, one_ptr, one_dst, rows):
    """The CSR with the rings of vertices ``rows`` grown by one ring (the others unchanged)."""
    count = len(indptr) - 1
    sizes = np.diff(indptr)
    sub_ptr = np.concatenate([[0], np.cumsum(sizes[rows])])
    owner, rank = expand_ranges(sizes[rows])
    sub = neighbours[indptr[rows][owner] + rank]
    grown_ptr, grown = _grow_ring(sub_ptr, sub, one_ptr, one_dst, rows)
    new_sizes = sizes.copy()
    new_sizes[rows] = np.diff(grown_ptr)
    new_ptr = np.concatenate([[0], np.cumsum(new_sizes)])
    out = np.empty(new_ptr[-1], dtype=np.int64)
    keep = np.ones(count, dtype=bool)
    keep[rows] = False
    kept = np.flatnonzero(keep)
    owner, rank = expand_ranges(sizes[kept])
    out[new_ptr[kept][owner] + rank] = neighbours[indptr[kept][owner] + rank]
    owner, rank = expand_ranges(new_sizes[rows])
    out[new_ptr[rows][owner] + rank] = grown
    return new_ptr, out


def boundary_vertices(triangles, vertex_count):
    """(V,) True for vertices on an edge used by one triangle (or by more than two)."""
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    edges = edges[edges[:, 0] != edges[:, 1]]
    key, uses = np.unique(edges[:, 0] * vertex_count + edges[:, 1], return_counts=True)
    open_edges = key[uses != 2]
    flag = np.zeros(vertex_count, dtype=bool)
    flag[open_edges // vertex_count] = True
    flag[open_edges % vertex_count] = True
    return flag


def _grow_ring(indptr, neighbours, one_ptr, one_dst, rows):
    """Ring r+1 from ring r: ring r ∪ the 1-rings of its members, minus the vertex itself.

    (indptr, neighbours) is a CSR whose row i is the ring of vertex rows[i]; returns the
    grown CSR in the same row order.
    """
    count = len(one_ptr) - 1
    sizes = np.diff(indptr)
    through = one_ptr[neighbours + 1] - one_ptr[neighbours]  # 1-ring size of each ring member
    running = np.concatenate([[0], np.cumsum(through)])
    per_row = running[indptr[1:]] - running[indptr[:-1]]
    out_sizes = np.zeros(len(rows), dtype=np.int64)
    out = []
    # Chunked over rows so that the expanded (vertex, neighbour-of-neighbour) list stays bounded.
    for lo, hi in chunks_by_weight(per_row + sizes, PAIR_BUDGET):
        a, b = indptr[lo], indptr[hi]
        members = neighbours[a:b]
        owner = np.repeat(np.arange(lo, hi), sizes[lo:hi])
        member_owner, rank = expand_ranges(through[a:b])
        second = one_dst[one_ptr[members[member_owner]] + rank]
        src = np.concatenate([owner, owner[member_owner]])
        dst = np.concatenate([members, second])
        key = _sorted_unique(src * count + dst)
        src, dst = key // count, key % count
        keep = dst != rows[src]
        src, dst = src[keep], dst[keep]
        out.append(dst)
        out_sizes[lo:hi] = np.bincount(src - lo, minlength=hi - lo)
    ptr = np.concatenate([[0], np.cumsum(out_sizes)])
    return ptr, (np.concatenate(out) if out else np.zeros(0, dtype=np.int64))


def _fit_gradients(vertices, indptr, ring, axis, base, boundary, degree, stencils=None):
    """Fitted unit normals (V, 3) and a trust mask (V,) for the vertices that own rings.

    Vertices are processed in chunks of similar ring size (sorted by size), each ring padded
    to the chunk's largest. Each fit is linear in the ring's heights: its gradient is
    Σ_r c_r·h_r with stencils c (``_Stencils``) that depend only on the ring's position in the
    fit's tangent plane, made per degree when a chunk first needs it (the quadric only where a
    cubic is not trusted). ``stencils``: a ``_StencilCache`` of the rings fitted over the water
    plane (axis +z), reused where the vertices' xy are those it was made for (an animated height
    field); the rows whose axis is tilted are fitted afresh.
    """
    count = len(vertices)
    normals = base.copy()
    ok = np.zeros(count, dtype=bool)
    up = np.all(axis == _UP, axis=1)
    chunks = stencils.chunks(indptr, ring, vertices) if stencils is not None else None
    if chunks is None:
        chunks = [_Stencils.of(indptr, ring, rows, axis[rows]) for rows in _chunk_rows(indptr)]
        refit = False  # fitted with their own axes already
    else:
        refit = True
    u, v = _tangent_basis(axis)
    columns = [np.ascontiguousarray(vertices[:, 2])] + [np.ascontiguousarray(base[:, k]) for k in range(3)]
    columns = [None, None] + columns
    level = bool(np.all(base[:, 2] > np.cos(0.5 * FOLD_ANGLE - np.radians(0.1))))  # a gentle height field
    for chunk in chunks:
        rows = chunk.rows
        tilted = ~up[rows]
        fresh = None
        if refit and tilted.any():  # rings steeper than HEIGHT_FIELD_ANGLE: fitted in their own frame, this frame
            fresh = _Stencils.of(indptr, ring, rows[tilted], axis[rows[tilted]])
        nb, valid = chunk.nb, chunk.valid
        if tilted.any():
            h = np.einsum("nrj,nj->nr", vertices[nb] - vertices[rows][:, None, :], axis[rows])
            # Folds: a neighbour's normal far from the vertex's, or the ring not a graph over the frame.
            fold = (np.einsum("nrj,nj->nr", base[nb], base[rows]) < np.cos(FOLD_ANGLE)) | (
                np.einsum("nrj,nj->nr", base[nb], axis[rows]) <= 0.0)
        else:  # every axis is +z: the same values from the z column alone (d·ẑ is d_z exactly)
            h = columns[2][nb] - columns[2][rows][:, None]
            if level:  # no two normals within 0.5·FOLD_ANGLE − 0.1° of +z are FOLD_ANGLE apart
                fold = np.zeros(nb.shape, dtype=bool)
            else:
                own = base[rows]
                fold = ((columns[3][nb] * own[:, :1] + columns[4][nb] * own[:, 1:2] + columns[5][nb] * own[:, 2:])
                        < np.cos(FOLD_ANGLE)) | (columns[5][nb] <= 0.0)
        folded = np.any(fold & valid, axis=1)
        finite = np.all(np.isfinite(h), axis=1)
        gradient = np.zeros((len(rows), 2))
        trusted = np.zeros(len(rows), dtype=bool)
        for deg in (3, 2) if degree == 3 else (2,):
            want = ~trusted & ~folded & finite
            if deg == 3:
                want &= ~boundary[rows]
            if not want.any():
                continue
            coefficients, good, used = chunk.fit(deg, vertices)
            if fresh is not None:
                c, g, n = fresh.fit(deg, vertices)
                coefficients, good, used = coefficients.copy(), good.copy(), used.copy()
                coefficients[tilted] = 0.0
                coefficients[tilted, :, :c.shape[2]] = c
                good[tilted], used[tilted] = g, n
            want &= good & (used >= MIN_NEIGHBOURS[deg])
            if not want.any():
                continue
            if want.all():  # most chunks: no copies of the stencils
                g = np.einsum("njr,nr->nj", coefficients, h)
            else:
                g = np.einsum("njr,nr->nj", coefficients[want], h[want])
            fine = np.all(np.isfinite(g), axis=1)
            pick = np.flatnonzero(want)[fine]
            gradient[pick] = g[fine]
            trusted[pick] = True
        done = rows[trusted]
        nrm = axis[done] - gradient[trusted, :1] * u[done] - gradient[trusted, 1:] * v[done]
        normals[done] = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
        ok[done] = True
    return normals, ok


def _chunk_rows(indptr):
    """The vertices that own rings in chunks of similar ring size (≲ ``PAIR_BUDGET`` pairs each)."""
    sizes = np.diff(indptr)
    order = np.argsort(sizes, kind="stable")
    order = order[sizes[order] > 0]
    start, chunks = 0, []
    while start < len(order):
        width = int(sizes[order[start]])
        stop = start + max(1, PAIR_BUDGET // max(width, 1))
        width = int(sizes[order[min(stop, len(order)) - 1]])
        stop = min(len(order), start + max(1, PAIR_BUDGET // width))
        chunks.append(order[start:stop])
        start = stop
    return chunks


@dataclass(eq=False)
class _Stencils:
    """The fits of one chunk of vertices ``rows`` (n,) in the frames of their unit ``axis``
    (n, 3): their padded rings ``nb`` (n, R) (``valid`` marks the real slots) and, per degree
    once ``fit`` made it, (gradient stencils (n, 2, R) per unit height, a mask of the fits
    within ``MAX_CONDITION``, the neighbours off the vertex in the fit plane (n,))."""

    rows: np.ndarray
    nb: np.ndarray
    valid: np.ndarray
    axis: np.ndarray
    fits: dict

    @classmethod
    def of(cls, indptr, ring, rows, axis):
        sizes = np.diff(indptr)
        width = int(sizes[rows].max()) if len(rows) else 1
        slot = np.arange(width)
        valid = slot[None, :] < sizes[rows][:, None]
        nb = ring[np.where(valid, indptr[rows][:, None] + slot[None, :], 0)]  # (n, R)
        return cls(rows, nb, valid, axis, {})

    def fit(self, degree, vertices):
        """(stencils, trusted, used) of the fits of ``degree`` (made on the first call).

        The weighted least-squares fit of the heights h_r = (p_r − p)·axis over the scaled
        tangent coordinates solves Jacobi-scaled normal equations M g = Bᵀ W h; its gradient
        is (M⁻¹ Bᵀ W)[:2] h / scale, whose rows are the stencils."""
        if degree not in self.fits:
            d = vertices[self.nb] - vertices[self.rows][:, None, :]
            u, v = _tangent_basis(self.axis)
            x = np.einsum("nrj,nj->nr", d, u)
            y = np.einsum("nrj,nj->nr", d, v)
            r2 = np.where(self.valid, x * x + y * y, 0.0)
            used = np.count_nonzero(r2 > 0.0, axis=1)
            scale = np.sqrt(r2.sum(axis=1) / np.maximum(used, 1))
            inv = np.divide(1.0, scale, out=np.zeros_like(scale), where=scale > 0)[:, None]
            x, y = x * inv, y * inv
            weight = np.exp(-0.5 * (x * x + y * y) / WEIGHT_WIDTH**2) * (r2 > 0.0)
            basis = _monomials(x, y, 9 if degree == 3 else 5)  # (n, R, terms)
            weighted = basis * weight[:, :, None]
            matrix = np.matmul(weighted.transpose(0, 2, 1), basis)
            rows_of_inverse, good = _gradient_rows(matrix)  # (n, 2, k): the first two rows of M⁻¹
            coefficients = np.matmul(rows_of_inverse, weighted.transpose(0, 2, 1)) * inv[:, :, None]
            good &= np.all(np.isfinite(coefficients), axis=(1, 2))
            self.fits[degree] = (np.where(good[:, None, None], coefficients, 0.0), good, used)
        return self.fits[degree]


class _StencilCache:
    """The ring stencils of one water topology fitted over the water plane, reused while the
    vertices' xy stay those they were made for (a height-field animation moves only z)."""

    def __init__(self):
        self.xy = None
        self.made = None

    def chunks(self, indptr, ring, vertices):
        """The chunks' stencils (kept while xy stay), or None where they would hold more than
        ``STENCIL_CACHE_BYTES`` (a very large water: fitted per frame in bounded chunks instead)."""
        if len(ring) * STENCIL_BYTES_PER_NEIGHBOUR > STENCIL_CACHE_BYTES:
            return None
        xy = vertices[:, :2]
        if self.made is None or not np.array_equal(self.xy, xy):
            up = np.broadcast_to(_UP, (len(vertices), 3))
            self.made = [_Stencils.of(indptr, ring, rows, up[rows]) for rows in _chunk_rows(indptr)]
            self.xy = xy.copy()
        return self.made


@dataclass(eq=False)
class _Topology:
    """What one water topology (its welded triangles) gives the fits: the widened 2-rings
    (CSR), the boundary vertices and the ring stencils over the water plane."""

    welded: np.ndarray
    rings: int
    degree: int
    indptr: np.ndarray
    ring: np.ndarray
    boundary: np.ndarray
    stencils: _StencilCache


class TopologyCache:
    """The last few water topologies' rings and fits (an animation keeps its topology): looked up
    by the welded triangle array itself, compared exactly, so any change of the triangles, of
    their order or of which vertices weld together makes a new entry."""

    def __init__(self, size=2):
        self.size = size
        self.entries = []
        self.hits = self.misses = 0

    def get(self, welded, count, rings, degree):
        for entry in self.entries:
            if (entry.rings == rings and entry.degree == degree and len(entry.boundary) == count
                    and np.array_equal(entry.welded, welded)):
                self.entries.remove(entry)
                self.entries.insert(0, entry)
                self.hits += 1
                return entry
        self.misses += 1
        entry = _Topology(welded.copy(), rings, degree, *_rings_for_fit(welded, count, rings, degree),
                          _StencilCache())
        self.entries.insert(0, entry)
        del self.entries[self.size:]
        return entry

    def clear(self):
        self.entries = []


TOPOLOGY_CACHE = TopologyCache()


def _rings_for_fit(welded, count, rings, degree):
    """(indptr, ring, boundary): each vertex's ``rings``-ring, widened (up to twice, one ring
    each) where it holds too few neighbours for the fit, and the boundary vertices."""
    indptr, ring = vertex_rings(welded, count, rings)
    boundary = boundary_vertices(welded, count)
    # Corners and other small rings reach one ring further (up to two) for enough neighbours.
    one_ptr, one_dst = _one_ring(welded, count)
    for _ in range(2):
        need = np.where(boundary | (degree == 2), MIN_NEIGHBOURS[2], MIN_NEIGHBOURS[3])
        short = np.flatnonzero((np.diff(indptr) < need + 3) & (np.diff(indptr) > 0))
        if not len(short):
            break
        indptr, ring = _widen_rings(indptr, ring, one_ptr, one_dst, short)
    return indptr, ring, boundary


def _gradient_rows(matrix):
    """The first two rows (n, 2, k) of M⁻¹ for symmetric positive semi-definite normal equations
    M (n, k, k), by Jacobi scaling, a relative ridge and Cholesky, and a mask of those whose
    condition number trace(M)·trace(M⁻¹) of the scaled system (≥ the 2-norm one, at most k²
    times it) is at most ``MAX_CONDITION``."""
    size = matrix.shape[1]
    diag = np.einsum("nii->ni", matrix)
    good = np.all(diag > 0.0, axis=1) & np.all(np.isfinite(matrix), axis=(1, 2))
    s = 1.0 / np.sqrt(np.where(good[:, None], diag, 1.0))
    scaled = matrix * s[:, :, None] * s[:, None, :]
    scaled[~good] = np.eye(size)
    scaled += RIDGE * np.eye(size)
    inverse_factor, factored = _inverse_cholesky_factor(scaled)  # L⁻¹, M = LLᵀ
    good &= factored
    condition = np.einsum("nii->n", scaled) * np.einsum("nij,nij->n", inverse_factor, inverse_factor)
    good &= condition <= MAX_CONDITION
    # (M⁻¹)[:2] = S (L⁻ᵀ L⁻¹)[:2] S with S the Jacobi scaling.
    rows = np.matmul(inverse_factor[:, :, :2].transpose(0, 2, 1), inverse_factor) * s[:, :2, None] * s[:, None, :]
    return rows, good


def _inverse_cholesky_factor(matrix):
    """L⁻¹ (n, k, k) for symmetric positive definite M = LLᵀ, and a mask of the matrices that
    factored with positive pivots.

    Cholesky (LAPACK), then a forward substitution vectorised over n (k steps): numpy 1.26's
    batched ``inv``/``solve`` call OpenBLAS once per tiny matrix with a threading overhead that
    made them 25× slower on two busy cores. Should the factorisation refuse the batch, the
    matrices are factored here instead (same k steps).
    """
    k = matrix.shape[1]
    try:
        lower = np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        lower = _cholesky(matrix)
    pivots = np.einsum("nii->ni", lower)
    ok = np.all(pivots > 1e-14, axis=1) & np.all(np.isfinite(lower), axis=(1, 2))
    pivots = np.where(ok[:, None], pivots, 1.0)
    solved = np.zeros_like(matrix)
    for i in range(k):
        row = -np.einsum("nj,njk->nk", lower[:, i, :i], solved[:, :i, :])
        row[:, i] += 1.0
        solved[:, i, :] = row / pivots[:, i:i + 1]
    return solved, ok


def _cholesky(matrix):
    """Lower Cholesky factors vectorised over n; non-positive pivots give NaN rows (caught)."""
    k = matrix.shape[1]
    lower = np.zeros_like(matrix)
    for j in range(k):
        d = matrix[:, j, j] - np.einsum("nk,nk->n", lower[:, j, :j], lower[:, j, :j])
        lower[:, j, j] = np.sqrt(np.where(d > 0.0, d, np.nan))
        below = matrix[:, j + 1:, j] - np.einsum("nik,nk->ni", lower[:, j + 1:, :j], lower[:, j, :j])
        lower[:, j + 1:, j] = below / lower[:, j, j:j + 1]
    return lower


def _monomials(x, y, terms):
    """Fit basis: x, y, x², xy, y² (and x³, x²y, xy², y³ for 9 terms), shape (..., terms)."""
    columns = [x, y, x * x, x * y, y * y]
    if terms == 9:
        columns += [x * x * x, x * x * y, x * y * y, y * y * y]
    return np.stack(columns, axis=-1)


def _tangent_basis(axis):
    """Orthonormal (u, v) ⟂ each unit ``axis`` (V, 3); exactly x̂, ŷ where the axis is +z."""
    ref = np.where((np.abs(axis[:, 0]) < 0.9)[:, None], np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    u = ref - np.sum(ref * axis, axis=1, keepdims=True) * axis
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    return u, v


def _sorted_unique(keys):
    """Sorted distinct values of an int64 array (a sort and a mask: faster than hashing here)."""
    keys = np.sort(keys)
    return keys[np.concatenate([[True], keys[1:] != keys[:-1]])] if len(keys) else keys


def _indptr(sorted_owner, count):
    return np.concatenate([[0], np.cumsum(np.bincount(sorted_owner, minlength=count))]).astype(np.int64)


def _sum_by(index, values, count):
    """Row sums of ``values`` (N, 3) grouped by ``index`` (N,) into (count, 3)."""
    return np.stack([np.bincount(index, weights=values[:, k], minlength=count) for k in range(3)], axis=1)


def _unit(vectors, fallback):
    """Rows of ``vectors`` normalised; zero or non-finite rows become ``fallback``."""
    vectors = np.asarray(vectors, dtype=np.float64)
    length = np.linalg.norm(vectors, axis=1, keepdims=True)
    good = np.isfinite(length) & (length > 0.0)
    return np.where(good, vectors / np.where(good, length, 1.0), fallback)

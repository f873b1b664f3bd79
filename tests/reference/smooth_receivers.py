"""Analytic references for smooth-shaded receivers under flat water (PHYSICS.md, "Smooth-shaded
receivers"), independent of the extension's code.

Receivers are built here as corner arrays (uv (T, 3, 2), positions (T, 3, 3) m, normals
(T, 3, 3)) like ``ReceiverMesh``: a UV sphere and an open cylinder with radial (smooth) vertex
normals. Under flat water a sun's refracted light is one direction d with horizontal flux
density H = S·cos θᵢ·T(θᵢ); Blender shades a smooth face with the normalised barycentric blend
n̂_s of its corner normals, so a point x of a face lit from its front gets

    E(x) = H · max(0, n̂_s(x)·(−d)) / |d_z|      (0 on faces with n_f·(−d) ≤ 0: shadowed),

and a texel holds the area mean of E over its patch (``texel_means``: every face sampled at
the centroids of k² equal sub-triangles, each carrying a k⁻² share of the face's area).
"""

import numpy as np


def uv_sphere(centre, radius, segments=64, rings=32):
    """Blender's UV sphere: ``segments`` × ``rings`` quads (two triangles each; fans at the
    poles), UV (longitude/2π, latitude/π + ½), radial unit normals at the corners."""
    centre = np.asarray(centre, float)
    lon = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    lat = np.linspace(-0.5 * np.pi, 0.5 * np.pi, rings + 1)
    uv_u, uv_v = lon / (2.0 * np.pi), lat / np.pi + 0.5

    def vertex(i, j):
        n = np.array([np.cos(lat[j]) * np.cos(lon[i]), np.cos(lat[j]) * np.sin(lon[i]), np.sin(lat[j])])
        return centre + radius * n, n, (uv_u[i], uv_v[j])

    tris = []
    for i in range(segments):
        for j in range(rings):
            a, b, c, d = vertex(i, j), vertex(i + 1, j), vertex(i + 1, j + 1), vertex(i, j + 1)
            if j > 0:
                tris.append((a, b, c))
            if j < rings - 1:
                tris.append((a, c, d))
    return _corners(tris)


def open_cylinder(centre, radius, length, segments=48, axis=0):
    """An open cylinder (no caps) of ``segments`` quads round ``axis`` (0: x, 1: y) through
    ``centre``, UV (angle/2π, position along the axis / length), radial unit corner normals."""
    centre = np.asarray(centre, float)
    ang = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    a1, a2 = [k for k in range(3) if k != axis][:2]
    along = np.array([-0.5, 0.5]) * length

    def vertex(i, j):
        n = np.zeros(3)
        n[a1], n[a2] = np.cos(ang[i]), np.sin(ang[i])
        p = centre + radius * n
        p[axis] += along[j]
        return p, n, (ang[i] / (2.0 * np.pi), float(j))

    tris = []
    for i in range(segments):
        a, b, c, d = vertex(i, 0), vertex(i + 1, 0), vertex(i + 1, 1), vertex(i, 1)
        tris += [(a, b, c), (a, c, d)]
    return _corners(tris)


def _corners(tris):
    pos = np.array([[c[0] for c in t] for t in tris])
    nrm = np.array([[c[1] for c in t] for t in tris])
    uv = np.array([[c[2] for c in t] for t in tris])
    return uv, pos, nrm


def smooth_irradiance(positions, normals, bary, direction, h):
    """E at barycentrics ``bary`` (m, 3) of faces (m, 3, 3): H·max(0, n̂_s·(−d))/|d_z|, 0 where
    the face's geometric normal (oriented with its corner normals) does not face −d."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    face = np.cross(positions[:, 1] - positions[:, 0], positions[:, 2] - positions[:, 0])
    face *= np.where(np.sum(face * normals.sum(axis=1), axis=1) < 0.0, -1.0, 1.0)[:, None]
    blend = np.einsum("mk,mkd->md", bary, normals)
    blend /= np.linalg.norm(blend, axis=1, keepdims=True)
    lit = face @ -d > 0.0
    return np.where(lit, h * np.maximum(blend @ -d, 0.0) / abs(d[2]), 0.0)


def texel_means(uv, positions, normals, direction, h, width, height, k=12):
    """(height, width) area means of ``smooth_irradiance`` per texel (texel (i, j) the UV square
    [i/W, (i+1)/W] × [j/H, (j+1)/H]), texels no face reaches 0; and the patch areas (m²)."""
    # Centroids of the k² sub-triangles of a face, in barycentrics: upward and downward ones.
    up = [(i + 1 / 3, j + 1 / 3) for i in range(k) for j in range(k - i)]
    down = [(i + 2 / 3, j + 2 / 3) for i in range(k) for j in range(k - i - 1)]
    b12 = np.array(up + down) / k
    bary = np.column_stack([1.0 - b12.sum(axis=1), b12])  # (k², 3)
    area = 0.5 * np.linalg.norm(np.cross(positions[:, 1] - positions[:, 0], positions[:, 2] - positions[:, 0]),
                                axis=1)
    flux = np.zeros(width * height)
    patch = np.zeros(width * height)
    for b in bary:  # one sample per face per step: m = T points
        bb = np.broadcast_to(b, (len(positions), 3))
        e = smooth_irradiance(positions, normals, bb, direction, h)
        st = np.einsum("k,tkd->td", b, uv)
        i = np.clip(np.floor(st[:, 0] * width), 0, width - 1).astype(int)
        j = np.clip(np.floor(st[:, 1] * height), 0, height - 1).astype(int)
        da = area / len(bary)
        np.add.at(flux, j * width + i, e * da)
        np.add.at(patch, j * width + i, da)
    mean = np.divide(flux, patch, out=np.zeros_like(flux), where=patch > 0.0)
    return mean.reshape(height, width), patch.reshape(height, width)

"""Shared test helpers: water meshes from analytic fields, bin-averaged beam irradiance."""

import numpy as np

from addon.core.light.beams import build_beams
from addon.core.light.lights import Light
from addon.core.mesh import vertex_normals
from addon.core.receivers.cpu_irradiance import irradiance_at_points
from reference.height_fields import grid_mesh

IOR = 1.333


def sun_to_light(tilt_degrees, azimuth_degrees=0.0):
    """Unit vector to a sun ``tilt`` degrees from vertical (the sun stands toward +x at azimuth 0,
    so its light travels toward −x)."""
    tilt, azimuth = np.radians(tilt_degrees), np.radians(azimuth_degrees)
    return np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)])


def sun(to_light, strength=1.0, colour=(1.0, 1.0, 1.0)):
    return Light("SUN", np.asarray(colour, float), strength, direction=-np.asarray(to_light, float))


def field_beams(field, extent, n, light, ior=IOR):
    """Beams of an n×n grid mesh sampled on ``field``, with Blender-style smooth normals."""
    vertices, triangles = grid_mesh(field, extent, n)
    return build_beams(vertices, triangles, vertex_normals(vertices, triangles), light, ior)


def plane_bin_average(beams, plane, sub=4, mode="vector", evaluate=irradiance_at_points):
    """Beam irradiance averaged over each bin of a reference ``Plane`` (nv, nu), W/m².

    Each bin is sampled at sub×sub points whose footprints tile it, so the average is
    the bin's flux over its area, comparable with the photon tracer's histogram.
    """
    nu, nv = plane.nu, plane.nv
    fu = (np.arange(nu * sub) + 0.5) / (nu * sub) * plane.u_size
    fv = (np.arange(nv * sub) + 0.5) / (nv * sub) * plane.v_size
    uu, vv = np.meshgrid(fu, fv)
    points = (np.asarray(plane.origin, float)[None, :] + uu.reshape(-1, 1) * np.asarray(plane.u_axis, float)
              + vv.reshape(-1, 1) * np.asarray(plane.v_axis, float))
    normals = np.broadcast_to(plane.normal, points.shape)
    e = evaluate(beams, points, normals, mode)[:, 0]
    return e.reshape(nv, sub, nu, sub).mean(axis=(1, 3))


def rel_l1(values, reference):
    """Σ|values − reference| / Σ|reference| (dimensionless)."""
    return float(np.abs(values - reference).sum() / np.abs(reference).sum())

"""Shader programs from ``gpu_shaders/*.glsl``, built lazily through ``GPUShaderCreateInfo``.

Each program knows the uniforms its create-info declares, so setting one it does not
declare is an error (a misspelt name never fails silently); constants shared with Python
(the beam layout, list widths) reach the GLSL as defines. Nothing is compiled at import or
register time; ``free()`` drops the cache (unregister, file load).
"""

import functools
import os

from ..core.light import beam_layout
from . import resources

SHADER_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                          "gpu_shaders")

_INT_TYPES = {"INT", "IVEC2", "IVEC3", "IVEC4", "UINT", "BOOL"}
_programs = {}


@functools.cache
def glsl(name):
    with open(os.path.join(SHADER_DIR, f"{name}.glsl"), encoding="utf-8") as handle:
        return handle.read()


class Program:
    """A compiled shader and the uniforms it declares (name → kind: a GLSL type, ``sampler``
    or ``image``)."""

    def __init__(self, name, shader, uniforms):
        self.name = name
        self.shader = shader
        self.uniforms = dict(uniforms)

    def bind(self):
        self.shader.bind()

    def set(self, name, value):
        """Set a declared uniform; ``KeyError`` for a name the shader does not declare. A declared
        uniform that this variant's GLSL never reads (Blender then raises ``ValueError``) is
        skipped. A sampler or image does not keep its texture alive: hold it until drawn."""
        kind = self.uniforms.get(name)
        if kind is None:
            raise KeyError(f"the {self.name} shader declares no uniform {name!r} "
                           f"(it has {', '.join(sorted(self.uniforms))})")
        try:
            if kind == "sampler":
                self.shader.uniform_sampler(name, value)
            elif kind == "image":
                self.shader.image(name, value)
            elif kind in _INT_TYPES:
                self.shader.uniform_int(name, value)
            else:
                self.shader.uniform_float(name, value)
        except ValueError:
            pass  # declared, but optimised out of this variant


class _Spec:
    """Collects a create-info and the names it declares."""

    def __init__(self, name, defines=()):
        import gpu

        self.name = name
        self.info = gpu.types.GPUShaderCreateInfo()
        self.uniforms = {}
        for key, value in defines:
            self.info.define(key, value)

    def push(self, kind, name):
        self.info.push_constant(kind, name)
        self.uniforms[name] = kind

    def sampler(self, slot, kind, name):
        self.info.sampler(slot, kind, name)
        self.uniforms[name] = "sampler"

    def image(self, slot, fmt, kind, name, qualifiers):
        self.info.image(slot, fmt, kind, name, qualifiers=qualifiers)
        self.uniforms[name] = "image"

    def build(self):
        import gpu

        try:
            shader = gpu.shader.create_from_info(self.info)
        except Exception as error:  # Blender raises a bare Exception; the GLSL log is on stderr
            raise RuntimeError(f"Caustic Volumes: the {self.name} shader failed to compile ({error}); "
                               "see the console for the GLSL log") from None
        resources.count("shader")
        return Program(self.name, shader, self.uniforms)


def _cached(key, make):
    program = _programs.get(key)
    if program is None:
        program = _programs[key] = make().build()
    return program


def _beam_spec(name, reach=False):
    from .packing import INT_BASE, LIST_WIDTH

    defines = beam_layout.glsl_defines() + (("LIST_WIDTH", str(LIST_WIDTH)), ("INT_BASE", str(INT_BASE)))
    spec = _Spec(name, defines + ((("REACH", "1"),) if reach else ()))
    if reach:  # underwater shadows: the beam textures' reach fields, a tolerance in m
        spec.push("FLOAT", "reach_bias")
    return spec


def _beam_source(*names):
    return beam_layout.glsl_source() + "".join(glsl(n) for n in ("beam_lib", *names))


def gbuffer(uv_space):
    """Receivers' G-buffer: position, shading normal, albedo (w: the receiver's id; screen or UV space)."""
    def make():
        import gpu

        spec = _Spec("G-buffer", (("UV_SPACE", "1"),) if uv_space else ())
        iface = gpu.types.GPUStageInterfaceInfo(f"cv_gbuffer_iface_{int(uv_space)}")
        iface.smooth("VEC3", "v_pos")
        iface.smooth("VEC3", "v_nrm")
        iface.flat("VEC3", "v_albedo")
        iface.flat("FLOAT", "v_rid")
        for slot, (kind, name) in enumerate((("VEC3", "pos"), ("VEC3", "nrm"), ("VEC2", "uv"), ("VEC3", "albedo"),
                                             ("FLOAT", "rid"))):
            spec.info.vertex_in(slot, kind, name)
        spec.info.vertex_out(iface)
        spec.push("MAT4", "VP")
        for slot, name in enumerate(("out_pos", "out_nrm", "out_albedo")):
            spec.info.fragment_out(slot, "VEC4", name)
        spec.info.vertex_source(glsl("gbuffer_vert"))
        spec.info.fragment_source(glsl("gbuffer_frag"))
        return spec
    return _cached(("gbuffer", uv_space), make)


def _fullscreen_spec(name, fragment, push, samplers, defines=()):
    """A pass drawn with the full-screen triangle: push constants and samplers as (kind, name)."""
    spec = _Spec(name, defines)
    spec.info.vertex_in(0, "VEC2", "pos")
    for kind, uniform in push:
        spec.push(kind, uniform)
    for slot, uniform in enumerate(samplers):
        spec.sampler(slot, "FLOAT_2D", uniform)
    spec.info.fragment_out(0, "VEC4", "out_color")
    spec.info.vertex_source(glsl("fullscreen_vert"))
    spec.info.fragment_source(glsl(fragment))
    return spec


def depth_prepass():
    """Writes each G-buffer point's depth, nudged towards the eye."""
    def make():
        spec = _fullscreen_spec("depth pre-pass", "depth_prepass_frag",
                                (("MAT4", "VP"), ("VEC3", "eye"), ("FLOAT", "bias")), ("gbuf_pos",))
        spec.info.depth_write("ANY")
        return spec
    return _cached(("depth_prepass",), make)


def beam_volumes(reach=False):
    """Every beam as an instanced convex proxy with the exact per-pixel test; ``reach``: with the
    underwater shadows (the pixel's receiver id from the G-buffer's albedo w)."""
    def make():
        import gpu

        spec = _beam_spec("beam volume", reach)
        iface = gpu.types.GPUStageInterfaceInfo(f"cv_beam_iface_{int(reach)}")
        for k in range(beam_layout.BEAM_TEXELS if reach else beam_layout.CORE_TEXELS):
            iface.flat("VEC4", f"v_t{k}")
        iface.flat("VEC2", "v_span")
        spec.info.vertex_in(0, "VEC3", "corner")
        spec.info.vertex_out(iface)
        spec.push("MAT4", "VP")
        spec.push("FLOAT", "pad")
        spec.push("INT", "list_offset")
        spec.sampler(0, "FLOAT_2D", "beams")
        spec.sampler(1, "FLOAT_2D", "gbuf_pos")
        spec.sampler(2, "FLOAT_2D", "draw_list")
        if reach:
            spec.sampler(3, "FLOAT_2D", "gbuf_albedo")
        spec.info.fragment_out(0, "VEC4", "out_acc")
        spec.info.vertex_source(_beam_source("beam_proxy_vert"))
        spec.info.fragment_source(_beam_source("beam_proxy_frag"))
        return spec
    return _cached(("beam_volumes", reach), make)


def gather(reach=False):
    """UV-space bakes: each sample point loops over its candidate beams (compute); ``reach``: with
    the underwater shadows, every sample of a dispatch on receiver ``receiver``."""
    def make():
        spec = _beam_spec("UV gather", reach)
        spec.push("INT", "sample_count")
        if reach:
            spec.push("FLOAT", "receiver")
        for slot, name in enumerate(("beams", "sample_pos", "sample_cell", "cell_start", "cell_beams")):
            spec.sampler(slot, "FLOAT_2D", name)
        spec.image(0, "RGBA32F", "FLOAT_2D", "out_acc", {"WRITE"})
        spec.info.local_group_size(64, 1)
        spec.info.compute_source(_beam_source("gather_comp"))
        return spec
    return _cached(("gather", reach), make)


def composite(vector, shaded):
    """Resolves the accumulated light into irradiance or the shaded lighting model."""
    def make():
        defines = ((("VECTOR", "1"),) if vector else ()) + ((("SHADED", "1"),) if shaded else ())
        return _fullscreen_spec("composite", "composite_frag",
                                (("VEC3", "colour"), ("VEC3", "flat_to_light"), ("FLOAT", "ambient")),
                                ("accum", "gbuf_nrm", "gbuf_albedo"), defines)
    return _cached(("composite", vector, shaded), make)


def preview_receiver(uv_cache):
    """The viewport preview's receivers lit by their caustics, albedo·(K_a + strength·E)/π, with E
    from their UV-space textures (``uv_cache``) or from a screen-space caustic image."""
    def make():
        import gpu

        spec = _Spec("preview receiver", (("UV_CACHE", "1"),) if uv_cache else ())
        iface = gpu.types.GPUStageInterfaceInfo(f"cv_preview_iface_{int(uv_cache)}")
        iface.smooth("VEC2", "v_uv")
        iface.flat("VEC3", "v_albedo")
        for slot, (kind, name) in enumerate((("VEC3", "pos"), ("VEC2", "uv"), ("VEC3", "albedo"))):
            spec.info.vertex_in(slot, kind, name)
        spec.info.vertex_out(iface)
        spec.push("MAT4", "VP")
        spec.push("FLOAT", "strength")
        spec.push("FLOAT", "ambient")
        spec.push("VEC2", "scale")
        spec.sampler(0, "FLOAT_2D", "caustic")
        if not uv_cache:
            spec.sampler(1, "FLOAT_2D", "coverage")
        spec.info.fragment_out(0, "VEC4", "out_color")
        spec.info.vertex_source(glsl("preview_receiver_vert"))
        spec.info.fragment_source(glsl("preview_receiver_frag"))
        return spec
    return _cached(("preview_receiver", uv_cache), make)


def preview_blit():
    """Copies the preview's receiver image into the bound target (added, or written as it is)."""
    def make():
        return _fullscreen_spec("preview blit", "preview_blit_frag", (("FLOAT", "alpha_scale"),), ("overlay",))
    return _cached(("preview_blit",), make)


def free():
    """Drop every compiled program (they are rebuilt on next use)."""
    _programs.clear()

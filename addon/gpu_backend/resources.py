"""Shaders (from ``gpu_shaders/*.glsl``), textures and batches, created lazily and cached."""

import contextlib
import functools
import os

import numpy as np

from .packing import BEAM_TEX_WIDTH, BEAM_TEXELS, LIST_WIDTH

SHADER_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                          "gpu_shaders")


@functools.cache
def glsl(name):
    with open(os.path.join(SHADER_DIR, f"{name}.glsl"), encoding="utf-8") as handle:
        return handle.read()


def _beam_defines(info):
    info.define("BEAM_TEXELS", str(BEAM_TEXELS))
    info.define("BEAM_TEX_WIDTH", str(BEAM_TEX_WIDTH))
    info.define("LIST_WIDTH", str(LIST_WIDTH))


def _create(info, what):
    import gpu

    try:
        return gpu.shader.create_from_info(info)
    except Exception as error:  # Blender raises a bare Exception; the GLSL log is on stderr
        raise RuntimeError(f"Caustic Volumes: the {what} shader failed to compile ({error}); "
                           "see the console for the GLSL log") from None


@functools.cache
def gbuffer_shader(uv_space):
    import gpu

    info = gpu.types.GPUShaderCreateInfo()
    if uv_space:
        info.define("UV_SPACE", "1")
    iface = gpu.types.GPUStageInterfaceInfo(f"cv_gbuffer_iface_{int(uv_space)}")
    iface.smooth("VEC3", "v_pos")
    iface.smooth("VEC3", "v_nrm")
    iface.flat("VEC3", "v_albedo")
    info.vertex_in(0, "VEC3", "pos")
    info.vertex_in(1, "VEC3", "nrm")
    info.vertex_in(2, "VEC2", "uv")
    info.vertex_in(3, "VEC3", "albedo")
    info.vertex_out(iface)
    info.push_constant("MAT4", "VP")
    info.fragment_out(0, "VEC4", "out_pos")
    info.fragment_out(1, "VEC4", "out_nrm")
    info.fragment_out(2, "VEC4", "out_albedo")
    info.vertex_source(glsl("gbuffer_vert"))
    info.fragment_source(glsl("gbuffer_frag"))
    return _create(info, "G-buffer")


@functools.cache
def depth_prepass_shader():
    import gpu

    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC2", "pos")
    info.push_constant("MAT4", "VP")
    info.push_constant("VEC3", "eye")
    info.push_constant("FLOAT", "bias")
    info.sampler(0, "FLOAT_2D", "gbuf_pos")
    info.depth_write("ANY")
    info.fragment_out(0, "VEC4", "out_color")
    info.vertex_source(glsl("fullscreen_vert"))
    info.fragment_source(glsl("depth_prepass_frag"))
    return _create(info, "depth pre-pass")


@functools.cache
def beam_proxy_shader():
    import gpu

    info = gpu.types.GPUShaderCreateInfo()
    _beam_defines(info)
    iface = gpu.types.GPUStageInterfaceInfo("cv_beam_iface")
    for k in range(5):
        iface.flat("VEC4", f"v_t{k}")
    info.vertex_in(0, "VEC3", "corner")
    info.vertex_out(iface)
    info.push_constant("MAT4", "VP")
    info.push_constant("FLOAT", "pad")
    info.sampler(0, "FLOAT_2D", "beams")
    info.sampler(1, "FLOAT_2D", "gbuf_pos")
    info.fragment_out(0, "VEC4", "out_acc")
    info.vertex_source(glsl("beam_lib") + glsl("beam_proxy_vert"))
    info.fragment_source(glsl("beam_lib") + glsl("beam_proxy_frag"))
    return _create(info, "beam volume")


@functools.cache
def gather_shader():
    import gpu

    info = gpu.types.GPUShaderCreateInfo()
    _beam_defines(info)
    info.push_constant("INT", "sample_count")
    info.sampler(0, "FLOAT_2D", "beams")
    info.sampler(1, "FLOAT_2D", "sample_pos")
    info.sampler(2, "FLOAT_2D", "sample_cell")
    info.sampler(3, "FLOAT_2D", "cell_start")
    info.sampler(4, "FLOAT_2D", "cell_beams")
    info.image(0, "RGBA32F", "FLOAT_2D", "out_acc", qualifiers={"WRITE"})
    info.local_group_size(64, 1)
    info.compute_source(glsl("beam_lib") + glsl("gather_comp"))
    return _create(info, "UV gather")


@functools.cache
def composite_shader(vector, shaded):
    import gpu

    info = gpu.types.GPUShaderCreateInfo()
    if vector:
        info.define("VECTOR", "1")
    if shaded:
        info.define("SHADED", "1")
    info.vertex_in(0, "VEC2", "pos")
    info.push_constant("VEC3", "colour")
    info.push_constant("VEC3", "flat_to_light")
    info.push_constant("FLOAT", "ambient")
    info.sampler(0, "FLOAT_2D", "accum")
    info.sampler(1, "FLOAT_2D", "gbuf_nrm")
    info.sampler(2, "FLOAT_2D", "gbuf_albedo")
    info.fragment_out(0, "VEC4", "out_color")
    info.vertex_source(glsl("fullscreen_vert"))
    info.fragment_source(glsl("composite_frag"))
    return _create(info, "composite")


@contextlib.contextmanager
def saved_state():
    """Restore blend, depth test and depth mask (the state Blender can report) on exit, and
    reset face culling and the colour mask to Blender's defaults, even if a pass fails."""
    import gpu

    blend, depth_test, depth_mask = gpu.state.blend_get(), gpu.state.depth_test_get(), gpu.state.depth_mask_get()
    try:
        yield
    finally:
        gpu.state.blend_set(blend)
        gpu.state.depth_test_set(depth_test)
        gpu.state.depth_mask_set(depth_mask)
        gpu.state.face_culling_set("NONE")
        gpu.state.color_mask_set(True, True, True, True)


def texture(data):
    """RGBA32F texture from (rows, width, 4) float32 data (row 0 = bottom)."""
    import gpu

    array = np.ascontiguousarray(data, dtype=np.float32)
    rows, width, _ = array.shape
    return gpu.types.GPUTexture((width, rows), format="RGBA32F",
                                data=gpu.types.Buffer("FLOAT", array.size, array.ravel()))


def read_texture(tex, rows, width):
    return np.asarray(tex.read(), dtype=np.float32).reshape(rows, width, 4)


def set_uniform(shader, kind, name, value):
    """Set a uniform the compiler may have dropped (then Blender raises ValueError)."""
    try:
        getattr(shader, f"uniform_{kind}")(name, value)
    except ValueError:
        pass


def matrix_arg(matrix):
    """numpy 4×4 (row-major) → the column-major list ``uniform_float`` wants."""
    return np.asarray(matrix, dtype=np.float64).T.ravel().tolist()


# Box corners: index = x + 2y + 4z; triangles counter-clockwise seen from outside.
BOX_CORNERS = [(i & 1, (i >> 1) & 1, (i >> 2) & 1) for i in range(8)]
BOX_TRIS = [(0, 2, 3), (0, 3, 1), (4, 5, 7), (4, 7, 6), (0, 4, 6), (0, 6, 2),
            (1, 3, 7), (1, 7, 5), (0, 1, 5), (0, 5, 4), (2, 6, 7), (2, 7, 3)]


@functools.cache
def box_batch():
    import gpu

    fmt = gpu.types.GPUVertFormat()
    fmt.attr_add(id="corner", comp_type="F32", len=3, fetch_mode="FLOAT")
    vbo = gpu.types.GPUVertBuf(fmt, 8)
    vbo.attr_fill("corner", BOX_CORNERS)
    return gpu.types.GPUBatch(type="TRIS", buf=vbo, elem=gpu.types.GPUIndexBuf(type="TRIS", seq=BOX_TRIS))


@functools.cache
def fullscreen_batch():
    import gpu

    fmt = gpu.types.GPUVertFormat()
    fmt.attr_add(id="pos", comp_type="F32", len=2, fetch_mode="FLOAT")
    vbo = gpu.types.GPUVertBuf(fmt, 3)
    vbo.attr_fill("pos", [(-1, -1), (3, -1), (-1, 3)])
    return gpu.types.GPUBatch(type="TRIS", buf=vbo)

"""Choosing a host, and what importing the GPU layer pulls in."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gpu_hosts import HOST_NAMES, host_or_skip

from caustic_addon.gpu.host import GPUUnavailable, get_host

ROOT = Path(__file__).resolve().parents[1]


def _py(code):
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()[-1]


def test_import_pulls_in_no_gl():
    out = _py(
        "import sys, caustic_addon.gpu, caustic_addon.gpu.passes.uv_curvature, caustic_addon.gpu.kernel;"
        "print(sorted(m for m in ('gpu', 'bpy', 'moderngl', 'glcontext') if m in sys.modules))"
    )
    assert out == "[]"


def test_auto_without_blender_is_moderngl():
    assert _py("from caustic_addon.gpu import get_host; print(get_host('auto').name)") == "moderngl"


def test_nothing_available_is_a_clear_error():
    out = _py(
        "import sys; sys.modules['moderngl'] = None\n"
        "from caustic_addon.gpu import get_host, GPUUnavailable\n"
        "try:\n    get_host('auto')\nexcept GPUUnavailable as e:\n    print('GPUUnavailable:', e)\n"
    )
    assert out.startswith("GPUUnavailable: No GPU context could be made: moderngl is not installed")


def test_blender_outside_blender_is_a_clear_error():
    out = _py(
        "from caustic_addon.gpu import get_host, GPUUnavailable\n"
        "try:\n    get_host('blender')\nexcept GPUUnavailable as e:\n    print('GPUUnavailable:', e)\n"
    )
    assert out.startswith("GPUUnavailable: Blender's gpu module is not importable")


def test_unknown_backend():
    with pytest.raises(ValueError, match="unknown GPU backend"):
        get_host("vulkan")
    assert issubclass(GPUUnavailable, RuntimeError)


@pytest.mark.parametrize("name", HOST_NAMES)
def test_additive_blend_depth_and_several_targets(name):
    """The interface's promises: float32 round trip, dst = src + dst on all channels, depth test."""
    from caustic_addon.gpu.host import ShaderSpec

    h = host_or_skip(name)
    spec = ShaderSpec(
        name=f"test_blend_{name}",
        vertex_source="void main() { v_col = col; gl_Position = vec4(pos, 1.0); }",
        fragment_source="void main() { out_a = v_col; out_b = v_col * scale + offset; }",
        vertex_in=(("vec3", "pos"), ("vec4", "col")),
        varyings=(("flat", "vec4", "v_col"),),
        fragment_out=("out_a", "out_b"),
        uniforms=(("float", "scale"), ("vec4", "offset"), ("mat4", "unused_matrix")),
        libraries=(),
    )
    data = np.random.default_rng(0).normal(size=(3, 5, 4)).astype(np.float32) * 1e5
    t = h.texture(5, 3, data)
    assert np.array_equal(h.read_texture(t), data)
    ta, tb = h.texture(8, 8), h.texture(8, 8)
    fb = h.framebuffer([ta, tb], depth=True)
    prog = h.program(spec)
    big = np.array([[-1, -1], [3, -1], [-1, 3]], np.float32)
    pos = np.concatenate([np.c_[big, np.full(3, z, np.float32)] for z in (0.5, 0.0)])
    col = np.repeat(np.array([[1, 2, 3, 0.25], [10, 20, 30, 0.5]], np.float32), 3, axis=0)
    mesh = h.mesh(prog, {"pos": pos, "col": col})
    u = {"scale": 2.0, "offset": (0.5, 0, 0, 1e-3), "unused_matrix": np.eye(4)}
    h.clear(fb, color=(1, 1, 1, 1))
    h.draw(fb, prog, mesh, uniforms=u, blend="additive")
    assert np.allclose(h.read(fb, 0), [12, 23, 34, 1.75])
    assert np.allclose(h.read(fb, 1), [1 + 23, 1 + 44, 1 + 66, 1 + 1.5 + 2e-3])
    h.clear(fb)
    h.draw(fb, prog, mesh, uniforms=u, depth_test=True)  # the second triangle is nearer
    assert np.array_equal(h.read(fb, 0), np.broadcast_to(np.float32([10, 20, 30, 0.5]), (8, 8, 4)))
    h.release(mesh, prog, fb, ta, tb, t)


@pytest.mark.parametrize("name", HOST_NAMES)
def test_cull_and_clear_rect(name):
    """cull='back' drops clockwise triangles (window coordinates), 'front' counter-clockwise ones;
    clear(rect=...) touches only that rectangle, depth included."""
    from caustic_addon.gpu.host import ShaderSpec

    h = host_or_skip(name)
    spec = ShaderSpec(
        name=f"test_cull_{name}",
        vertex_source="void main() { v_col = col; gl_Position = vec4(pos, 1.0); }",
        fragment_source="void main() { out_a = v_col; }",
        vertex_in=(("vec3", "pos"), ("vec4", "col")),
        varyings=(("flat", "vec4", "v_col"),),
        fragment_out=("out_a",),
        libraries=(),
    )
    t = h.texture(8, 8)
    fb = h.framebuffer([t], depth=True)
    prog = h.program(spec)
    # both cover the centre of the 8x8 target, drawn red (counter-clockwise) then green (clockwise)
    ccw = np.array([[-1, -1, 0.5], [3, -1, 0.5], [-1, 3, 0.5]], np.float32)
    cw = np.array([[1, 3, 0.5], [1, -1, 0.5], [-3, -1, 0.5]], np.float32)
    col = np.repeat(np.array([[1, 0, 0, 1], [0, 1, 0, 1]], np.float32), 3, axis=0)
    mesh = h.mesh(prog, {"pos": np.concatenate([ccw, cw]), "col": col})
    for cull, want in (("none", [0, 1, 0, 1]), ("back", [1, 0, 0, 1]), ("front", [0, 1, 0, 1])):
        h.clear(fb)
        h.draw(fb, prog, mesh, cull=cull)
        img = h.read(fb)
        assert np.array_equal(img[4, 4], np.float32(want)), cull
    # the red one alone, culled as front-facing: nothing
    h.clear(fb)
    h.draw(fb, prog, h.mesh(prog, {"pos": ccw, "col": col[:3]}), cull="front")
    assert not h.read(fb).any()
    h.clear(fb, color=(1, 1, 1, 1))
    h.draw(fb, prog, mesh, depth_test=True)  # depth 0.5 -> 0.75 in the buffer
    h.clear(fb, color=(0, 0, 0, 0), rect=(2, 1, 3, 4))
    img = h.read(fb)
    inside = np.zeros((8, 8), bool)
    inside[1:5, 2:5] = True
    assert not img[inside].any() and np.all(img[~inside, 3] == 1)
    # depth was reset inside the rect only: a farther triangle (depth 0.9) lands only there
    far = np.concatenate([ccw, cw]) * np.float32([1, 1, 0]) + np.float32([0, 0, 0.8])
    blue = np.tile(np.float32([0, 0, 1, 1]), (6, 1))
    h.draw(fb, prog, h.mesh(prog, {"pos": far, "col": blue}), depth_test=True)
    img = h.read(fb)
    assert np.all(img[inside] == np.float32([0, 0, 1, 1])) and not np.any(img[~inside, 2] == 1)
    with pytest.raises(ValueError, match="cull"):
        h.draw(fb, prog, mesh, cull="both")
    h.release(mesh, prog, fb, t)


@pytest.mark.parametrize("name", HOST_NAMES)
def test_new_textures_are_zero_even_where_memory_was_used(name):
    """texture() without data is zero (cleared on the GPU, not uploaded), also when the memory
    it gets was a released texture's."""
    h = host_or_skip(name)
    for _ in range(3):
        t = h.texture(64, 32, np.full((32, 64, 4), 7.0, np.float32))
        h.release(t)
        z = h.texture(64, 32)
        assert np.array_equal(h.read_texture(z), np.zeros((32, 64, 4), np.float32))
        h.release(z)


def _constant_spec(k: int):
    from caustic_addon.gpu.host import ShaderSpec

    return ShaderSpec(
        name=f"test_constant_{k}",
        vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }",
        fragment_source=f"void main() {{ out_a = vec4({k}.0, 0.0, 0.0, 1.0); }}",
        vertex_in=(("vec2", "pos"),),
        fragment_out=("out_a",),
        libraries=(),
    )


def test_blender_draw_binds_its_program_whatever_the_context_believes():
    """draw() runs its own program even where GL's current program is not the one Blender's
    context believes bound. Blender binds a shader only when the context's bound-shader pointer
    differs from it, and freeing the bound shader (a Python GPUShader dropped after drawing, as
    the preview's) leaves that pointer dangling: a shader allocated later at the same address was
    never bound, and the freed one's GL program ran instead (the preview's path search got the
    preview shader's output: non-finite records, garbage texels). Which address a new shader gets
    is the allocator's choice, so the test makes the same mismatch on purpose: another program
    made current behind Blender's back."""
    import ctypes
    import ctypes.util

    h = host_or_skip("blender")
    try:
        gl = ctypes.CDLL(ctypes.util.find_library("OpenGL") or "libOpenGL.so.0")
    except OSError as e:
        pytest.skip(f"no libOpenGL to make the mismatch with: {e}")
    if h.backend != "OPENGL":
        pytest.skip(f"the mismatch is made with GL calls; Blender runs {h.backend}")

    def current_program():
        v = ctypes.c_int(-1)
        gl.glGetIntegerv(0x8B8D, ctypes.byref(v))  # GL_CURRENT_PROGRAM
        return v.value

    fb = h.framebuffer([h.texture(4, 4)])
    a, b = h.program(_constant_spec(1)), h.program(_constant_spec(2))
    ma, mb = h.fullscreen_mesh(a), h.fullscreen_mesh(b)
    h.draw(fb, b, mb)
    assert (h.read(fb)[..., 0] == 2).all()
    b.native[0].bind()  # to learn b's GL program name (draw() leaves a built-in shader bound)
    b_name = current_program()
    for _ in range(2):
        h.draw(fb, a, ma)
        assert (h.read(fb)[..., 0] == 1).all()
        assert current_program() != b_name
        gl.glUseProgram(b_name)  # what a freed bound shader leaves: GL runs another program
        h.draw(fb, a, ma)
        assert (h.read(fb)[..., 0] == 1).all(), "draw() ran the program GL had current, not its own"
    h.release(ma, mb, a, b, fb, *fb.targets)

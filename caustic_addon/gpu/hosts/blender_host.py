"""Host on Blender's ``gpu`` module (OpenGL, Vulkan and Metal builds alike).

Create-info shaders only (no ``bgl``, no legacy ``GPUShader(vertex, fragment)``): the spec's
uniforms go into one std140 uniform block, read in the stage sources through ``#define name
block.name``, because push constants stop at 128 bytes (two mat4) and silently garble what lies
beyond on some drivers. ``gpu`` is imported only when a host is made, never when the add-on is
imported or registered.

Under ``bpy`` in background mode Blender's gpu module refuses to draw ("GPU functions for
drawing are not available in background mode") until Blender has made a GPU context; one tiny
Workbench render of a temporary scene does that (see ``warm_up_background_gpu``).
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile

import numpy as np

from ..host import (
    ATTRIBUTE_TYPES,
    UNIFORM_TYPES,
    Framebuffer,
    GPUUnavailable,
    Host,
    Mesh,
    Program,
    ShaderSpec,
    Texture,
    as_image,
    check_draw_modes,
    check_rect,
    check_textures,
    check_uniforms,
)

_TYPE = {
    "float": "FLOAT",
    "int": "INT",
    "vec2": "VEC2",
    "vec3": "VEC3",
    "vec4": "VEC4",
    "ivec2": "IVEC2",
    "ivec4": "IVEC4",
    "mat4": "MAT4",
}
_ALIGN_ORDER = {"mat4": 0, "vec4": 1, "ivec4": 1, "vec2": 2, "ivec2": 2, "float": 3, "int": 3}

_warmed_up = False


def _can_draw(gpu) -> bool:
    # A texture, not an offscreen buffer: making a GPUOffScreen binds and unbinds a framebuffer,
    # which inside a draw handler (or another offscreen's bind()) leaves the caller's framebuffer
    # unbound and its viewport at 0 x 0.
    try:
        tex = gpu.types.GPUTexture((1, 1), format="RGBA8")
    except SystemError:
        return False
    del tex
    return True


@contextlib.contextmanager
def _without_egl_noise():
    """Drop the 'EGL Error (0x3009)' lines Blender's GPU start-up writes to fd 2 (harmless: it
    probes configurations until one fits), so that a successful bake says nothing on stderr and
    an error still comes out as it is. Anything else written meanwhile is passed on."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            kept = [ln for ln in tmp.read().splitlines(keepends=True) if not ln.startswith(b"EGL Error")]
            if kept:
                os.write(2, b"".join(kept))


def warm_up_background_gpu():
    """Make Blender create its GPU context with one 4x4 Workbench render of a temporary scene.

    Touches nothing the user owns: the scene, its camera object and data are removed again, and
    the render result is left to Blender (it belongs to the temporary scene's render slot).
    """
    import bpy

    scene = bpy.data.scenes.new("caustic_gpu_warm_up")
    cam = bpy.data.cameras.new("caustic_gpu_warm_up")
    obj = bpy.data.objects.new("caustic_gpu_warm_up", cam)
    try:
        scene.collection.objects.link(obj)
        scene.camera = obj
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.resolution_x = 4
        scene.render.resolution_y = 4
        scene.render.resolution_percentage = 100
        with _without_egl_noise():
            bpy.ops.render.render(scene=scene.name)
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.cameras.remove(cam)
        bpy.data.scenes.remove(scene)


def _block_layout(spec: ShaderSpec):
    """Uniforms sorted by std140 alignment (so no padding is needed between them)."""
    order = sorted(spec.uniforms, key=lambda tn: _ALIGN_ORDER[tn[0]])
    size = sum(UNIFORM_TYPES[t] for t, _ in order) * 4
    pad = (-size) % 16
    return order, pad


def unbind_shader(gpu) -> None:
    """Move Blender's bound-shader pointer off any shader of ours (see :meth:`BlenderHost.draw`).

    ``gpu.shader.unbind()`` resets it on Blender 5.0 but not on 4.2 (measured with bpy 4.2.23:
    after it, ``bind()`` of the shader the context believed bound left another GL program
    current); binding one of Blender's built-in shaders, which Blender never frees, moves it on
    both."""
    gpu.shader.unbind()
    gpu.shader.from_builtin("UNIFORM_COLOR").bind()


class BlenderHost(Host):
    name = "blender"

    def __init__(self, warm_up: bool = True):
        global _warmed_up
        try:
            import gpu
        except ImportError:
            raise GPUUnavailable("Blender's gpu module is not importable here.") from None
        self._gpu = gpu
        if not _can_draw(gpu):
            if warm_up and not _warmed_up:
                try:
                    warm_up_background_gpu()
                except Exception as e:
                    raise GPUUnavailable(f"Blender could not make a GPU context ({e}).") from None
                _warmed_up = True
            if not _can_draw(gpu):
                raise GPUUnavailable(
                    "Blender's gpu module cannot draw in this session (background mode, no GPU context)."
                )
        self.renderer = gpu.platform.renderer_get()
        self.backend = gpu.platform.backend_type_get()

    # textures ---------------------------------------------------------------------------
    def _buffer(self, a: np.ndarray):
        return self._gpu.types.Buffer("FLOAT", a.size, a.reshape(-1))  # flat: shaped copies scramble

    def texture(self, width, height, data=None) -> Texture:
        if data is None:  # zero it on the GPU: uploading zeros costs 1 s at 4096^2 on llvmpipe
            t = self._gpu.types.GPUTexture((width, height), format="RGBA32F")
            fb = self._gpu.types.GPUFrameBuffer(color_slots=(t,))
            with fb.bind():
                fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            return Texture(t, width, height)
        a = as_image(data, width, height)
        t = self._gpu.types.GPUTexture((width, height), format="RGBA32F", data=self._buffer(a))
        return Texture(t, width, height)

    def read_texture(self, texture) -> np.ndarray:
        buf = texture.native.read()
        buf.dimensions = buf_size = texture.width * texture.height * 4  # shaped Buffers convert scrambled
        assert len(buf) == buf_size
        return np.array(buf, dtype=np.float32).reshape(texture.height, texture.width, 4)

    def texture_uncleared(self, width, height) -> Texture:
        return Texture(self._gpu.types.GPUTexture((width, height), format="RGBA32F"), width, height)

    def read_texture_owned(self, texture) -> np.ndarray:
        buf = texture.native.read()
        buf.dimensions = buf_size = texture.width * texture.height * 4  # flat, as read_texture
        assert len(buf) == buf_size
        # the array keeps the Buffer alive and shares its memory: no second copy
        return np.frombuffer(buf, dtype=np.float32).reshape(texture.height, texture.width, 4)

    def framebuffer(self, targets, depth=False) -> Framebuffer:
        targets = list(targets)
        if not 1 <= len(targets) <= 8 or len({t.size for t in targets}) != 1:
            raise ValueError("a framebuffer takes 1 to 8 colour targets of one size")
        d = None
        if depth:
            d = self._gpu.types.GPUTexture(targets[0].size, format="DEPTH_COMPONENT32F")
        fb = self._gpu.types.GPUFrameBuffer(depth_slot=d, color_slots=tuple(t.native for t in targets))
        return Framebuffer(fb, targets, d)

    def clear(self, framebuffer, color=(0.0, 0.0, 0.0, 0.0), depth=1.0, rect=None):
        rect = check_rect(framebuffer, rect)
        gpu = self._gpu
        fb = framebuffer.native
        with fb.bind():
            if rect is not None:
                gpu.state.scissor_test_set(True)
                gpu.state.scissor_set(*rect)
            try:
                if framebuffer.depth is not None:
                    fb.clear(color=tuple(float(c) for c in color), depth=float(depth))
                else:
                    fb.clear(color=tuple(float(c) for c in color))
            finally:
                if rect is not None:
                    gpu.state.scissor_test_set(False)

    # programs ---------------------------------------------------------------------------
    def program(self, spec) -> Program:
        gpu = self._gpu
        info = gpu.types.GPUShaderCreateInfo()
        for i, (t, n) in enumerate(spec.vertex_in):
            info.vertex_in(i, _TYPE[t], n)
        if spec.varyings:
            iface = gpu.types.GPUStageInterfaceInfo(f"{spec.name}_iface")
            for interp, t, n in spec.varyings:
                {"smooth": iface.smooth, "flat": iface.flat, "noperspective": iface.no_perspective}[interp](
                    _TYPE[t], n
                )
            info.vertex_out(iface)
        order, pad = _block_layout(spec)
        defines = ""
        if order:
            members = "".join(f"  {t} {n};\n" for t, n in order)
            members += "".join(f"  float _pad{i};\n" for i in range(pad // 4))
            struct = f"{spec.name}_Params"
            info.typedef_source(f"struct {struct} {{\n{members}}};\n")
            info.uniform_buf(0, struct, "cp_params")
            defines = "".join(f"#define {n} cp_params.{n}\n" for _, n in order)
        for unit, n in enumerate(spec.samplers):
            info.sampler(unit, "FLOAT_2D", n)
        for k, n in enumerate(spec.fragment_out):
            info.fragment_out(k, "VEC4", n)
        lib = spec.library_source()
        info.vertex_source(defines + lib + spec.vertex_source)
        info.fragment_source(defines + lib + spec.fragment_source)
        try:
            shader = gpu.shader.create_from_info(info)
        except Exception as e:
            raise RuntimeError(f"shader {spec.name!r} failed to build on Blender's gpu: {e}") from None
        ubo = None
        if order:
            ubo = gpu.types.GPUUniformBuf(self._pack(spec, {n: np.zeros(UNIFORM_TYPES[t]) for t, n in order}))
        return Program((shader, ubo, info), spec)

    def _pack(self, spec, values) -> bytes:
        order, pad = _block_layout(spec)
        parts = []
        for t, n in order:
            dt = np.int32 if t.startswith(("int", "ivec")) else np.float32
            parts.append(np.asarray(values[n], dtype=dt).reshape(-1).tobytes())
        parts.append(b"\0" * pad)
        return b"".join(parts)

    def mesh(self, program, attributes, indices=None) -> Mesh:
        gpu = self._gpu
        spec = program.spec
        names = [n for _, n in spec.vertex_in]
        if set(attributes) != set(names):
            raise ValueError(f"{spec.name}: attributes {sorted(attributes)} but program takes {names}")
        fmt = gpu.types.GPUVertFormat()
        arrays = {}
        for t, n in spec.vertex_in:
            fmt.attr_add(id=n, comp_type="F32", len=ATTRIBUTE_TYPES[t], fetch_mode="FLOAT")
            arrays[n] = np.ascontiguousarray(attributes[n], dtype=np.float32).reshape(-1, ATTRIBUTE_TYPES[t])
        counts = {len(a) for a in arrays.values()}
        if len(counts) != 1:
            raise ValueError(f"{spec.name}: attributes of different lengths {sorted(counts)}")
        (n_vert,) = counts
        vbo = gpu.types.GPUVertBuf(fmt, n_vert)
        for n, a in arrays.items():
            vbo.attr_fill(n, a if a.shape[1] > 1 else a.reshape(-1))
        if indices is not None:
            idx = np.ascontiguousarray(indices, dtype=np.int32).reshape(-1, 3)
            ibo = gpu.types.GPUIndexBuf(type="TRIS", seq=idx)
            batch = gpu.types.GPUBatch(type="TRIS", buf=vbo, elem=ibo)
            return Mesh(batch, idx.size)
        batch = gpu.types.GPUBatch(type="TRIS", buf=vbo)
        return Mesh(batch, n_vert)

    # drawing ----------------------------------------------------------------------------
    def draw(
        self,
        framebuffer,
        program,
        mesh,
        uniforms=None,
        textures=None,
        blend="none",
        depth_test=False,
        cull="none",
    ):
        check_draw_modes(blend, cull)
        gpu = self._gpu
        values = check_uniforms(program, uniforms or {})
        textures = check_textures(program, textures)
        shader, ubo, _ = program.native
        fb = framebuffer.native
        with fb.bind():
            gpu.state.viewport_set(0, 0, framebuffer.width, framebuffer.height)
            gpu.state.front_facing_set(False)  # counter-clockwise is front, as GL's default
            gpu.state.face_culling_set(cull.upper())
            # ADDITIVE_PREMULT is dst = src + dst on all channels; plain ADDITIVE weights by alpha.
            gpu.state.blend_set("ADDITIVE_PREMULT" if blend == "additive" else "NONE")
            if depth_test:
                gpu.state.depth_test_set("LESS_EQUAL")
                gpu.state.depth_mask_set(True)
            else:
                gpu.state.depth_test_set("NONE")
                gpu.state.depth_mask_set(False)
            try:
                # Blender binds a shader only when its context's bound-shader pointer differs, and
                # freeing the bound shader (any Python GPUShader dropped after drawing, as the
                # preview's) leaves that pointer dangling: a shader allocated later at the same
                # address was never bound and the freed one's GL program ran instead (the path
                # search got the preview shader's output: garbage records). Unbinding first makes
                # bind() really bind; unbinding after lets our programs be freed safely.
                unbind_shader(gpu)
                shader.bind()
                if ubo is not None:
                    ubo.update(self._pack(program.spec, values))
                    shader.uniform_block("cp_params", ubo)
                for name in program.spec.samplers:
                    shader.uniform_sampler(name, textures[name].native)
                mesh.native.draw(shader)
            finally:
                unbind_shader(gpu)
                gpu.state.face_culling_set("NONE")
                gpu.state.blend_set("NONE")
                gpu.state.depth_test_set("NONE")
                gpu.state.depth_mask_set(False)

    def read(self, framebuffer, slot=0) -> np.ndarray:
        w, h = framebuffer.width, framebuffer.height
        buf = self._gpu.types.Buffer("FLOAT", h * w * 4)  # flat: shaped Buffers convert scrambled
        fb = framebuffer.native
        with fb.bind():
            fb.read_color(0, 0, w, h, 4, slot, "FLOAT", data=buf)
        return np.array(buf, dtype=np.float32).reshape(h, w, 4)

    def release(self, *objects):
        # Blender frees GPU objects when their Python wrappers go; drop ours (a program unbound
        # first: see draw()).
        for obj in objects:
            if isinstance(obj, Program) and obj.native is not None:
                with contextlib.suppress(SystemError):  # no GPU context: nothing is bound
                    unbind_shader(self._gpu)
            obj.native = None

    def close(self):
        pass

"""Host on moderngl with a standalone (headless) EGL context.

Creating an EGL context makes it current, which would pull the rug from under Blender's own GL
context when both live in one process (tests, or moderngl chosen inside Blender). So the host
saves whatever EGL context is current, and every operation makes its own context current and
restores the previous one afterwards.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from contextlib import contextmanager

import numpy as np

from ..host import (
    ATTRIBUTE_TYPES,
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

_EGL_DRAW = 0x3059
_EGL_READ = 0x305A


class _EGLCurrent:
    """Save and restore the calling thread's current EGL context (whoever made it)."""

    def __init__(self):
        self.lib = None
        for name in ("libEGL.so.1", ctypes.util.find_library("EGL")):
            if not name:
                continue
            try:
                self.lib = ctypes.CDLL(name)
                break
            except OSError:
                continue
        if self.lib is not None:
            for f in ("eglGetCurrentDisplay", "eglGetCurrentContext", "eglGetCurrentSurface"):
                getattr(self.lib, f).restype = ctypes.c_void_p
            self.lib.eglGetCurrentSurface.argtypes = [ctypes.c_int]
            self.lib.eglMakeCurrent.argtypes = [ctypes.c_void_p] * 4
            self.lib.eglMakeCurrent.restype = ctypes.c_uint

    def save(self):
        if self.lib is None:
            return None
        ctx = self.lib.eglGetCurrentContext()
        if not ctx:
            return None
        return (
            self.lib.eglGetCurrentDisplay(),
            self.lib.eglGetCurrentSurface(_EGL_DRAW),
            self.lib.eglGetCurrentSurface(_EGL_READ),
            ctx,
        )

    def restore(self, saved):
        if saved is not None:
            self.lib.eglMakeCurrent(*saved)


def _declarations(spec: ShaderSpec, stage: str) -> str:
    lines = ["#version 330"]
    if stage == "vertex":
        lines += [f"in {t} {n};" for t, n in spec.vertex_in]
        lines += [f"{'' if i == 'smooth' else i + ' '}out {t} {n};" for i, t, n in spec.varyings]
    else:
        lines += [f"{'' if i == 'smooth' else i + ' '}in {t} {n};" for i, t, n in spec.varyings]
        lines += [f"layout(location = {k}) out vec4 {n};" for k, n in enumerate(spec.fragment_out)]
    lines += [f"uniform {t} {n};" for t, n in spec.uniforms]
    lines += [f"uniform sampler2D {n};" for n in spec.samplers]
    return "\n".join(lines) + "\n"


class ModernGLHost(Host):
    name = "moderngl"

    def __init__(self):
        try:
            import moderngl
        except ImportError as e:
            raise GPUUnavailable(f"moderngl is not installed ({e}).") from None
        self._mgl = moderngl
        self._egl = _EGLCurrent()
        saved = self._egl.save()
        try:
            self.ctx = moderngl.create_context(standalone=True, backend="egl", require=330)
        except Exception as e:  # glcontext raises plain Exceptions
            raise GPUUnavailable(
                f"moderngl could not create a headless EGL context ({e}); install Mesa's EGL "
                "(libegl1 libegl-mesa0 libgl1-mesa-dri)."
            ) from None
        finally:
            self._egl.restore(saved)
        self._depth = 0
        self._objects = []
        self.renderer = self.ctx.info.get("GL_RENDERER", "?")

    @contextmanager
    def _current(self):
        if self._depth:
            self._depth += 1
            try:
                yield
            finally:
                self._depth -= 1
            return
        saved = self._egl.save()
        self.ctx.__enter__()
        self._depth = 1
        try:
            yield
        finally:
            self._depth = 0
            self.ctx.__exit__(None, None, None)
            self._egl.restore(saved)

    def _keep(self, obj):
        self._objects.append(obj)
        return obj

    def texture(self, width, height, data=None) -> Texture:
        with self._current():
            raw = None if data is None else as_image(data, width, height).tobytes()
            t = self.ctx.texture((width, height), 4, data=raw, dtype="f4")
            if raw is None:  # zero it on the GPU: uploading zeros costs 1 s at 4096^2 on llvmpipe
                fbo = self.ctx.framebuffer(color_attachments=[t])
                fbo.clear(0.0, 0.0, 0.0, 0.0)
                fbo.release()
            t.filter = (self._mgl.NEAREST, self._mgl.NEAREST)
            t.repeat_x = t.repeat_y = False
        return self._keep(Texture(t, width, height))

    def read_texture(self, texture) -> np.ndarray:
        with self._current():
            raw = texture.native.read()
        return np.frombuffer(raw, np.float32).reshape(texture.height, texture.width, 4).copy()

    def texture_uncleared(self, width, height) -> Texture:
        with self._current():
            t = self.ctx.texture((width, height), 4, dtype="f4")
            t.filter = (self._mgl.NEAREST, self._mgl.NEAREST)
            t.repeat_x = t.repeat_y = False
        return self._keep(Texture(t, width, height))

    def read_texture_owned(self, texture) -> np.ndarray:
        out = np.empty((texture.height, texture.width, 4), np.float32)
        with self._current():
            texture.native.read_into(out)  # straight into the array: no bytes object, no copy
        return out

    def framebuffer(self, targets, depth=False) -> Framebuffer:
        targets = list(targets)
        if not 1 <= len(targets) <= 8 or len({t.size for t in targets}) != 1:
            raise ValueError("a framebuffer takes 1 to 8 colour targets of one size")
        with self._current():
            d = self.ctx.depth_texture(targets[0].size) if depth else None
            fbo = self.ctx.framebuffer(color_attachments=[t.native for t in targets], depth_attachment=d)
        return self._keep(Framebuffer(fbo, targets, d))

    def clear(self, framebuffer, color=(0.0, 0.0, 0.0, 0.0), depth=1.0, rect=None):
        rect = check_rect(framebuffer, rect)
        with self._current():
            framebuffer.native.use()
            framebuffer.native.scissor = None
            framebuffer.native.clear(*[float(c) for c in color], depth=float(depth), viewport=rect)

    def program(self, spec) -> Program:
        lib = spec.library_source()
        vs = _declarations(spec, "vertex") + lib + spec.vertex_source
        fs = _declarations(spec, "fragment") + lib + spec.fragment_source
        with self._current():
            try:
                prog = self.ctx.program(
                    vertex_shader=vs,
                    fragment_shader=fs,
                    fragment_outputs={n: i for i, n in enumerate(spec.fragment_out)},
                )
            except Exception as e:
                raise RuntimeError(f"shader {spec.name!r} failed to build on moderngl: {e}") from None
        return self._keep(Program(prog, spec))

    def mesh(self, program, attributes, indices=None) -> Mesh:
        spec = program.spec
        names = [n for _, n in spec.vertex_in]
        if set(attributes) != set(names):
            raise ValueError(f"{spec.name}: attributes {sorted(attributes)} but program takes {names}")
        n = None
        with self._current():
            content = []
            bufs = []
            for t, name in spec.vertex_in:
                a = np.ascontiguousarray(attributes[name], dtype=np.float32).reshape(-1, ATTRIBUTE_TYPES[t])
                if n is not None and len(a) != n:
                    raise ValueError(f"{spec.name}: attribute {name!r} has {len(a)} vertices, not {n}")
                n = len(a)
                if name not in program.native:  # optimised away by the compiler
                    continue
                b = self.ctx.buffer(a.tobytes())
                bufs.append(b)
                content.append((b, f"{ATTRIBUTE_TYPES[t]}f", name))
            ibo = None
            count = n
            if indices is not None:
                idx = np.ascontiguousarray(indices, dtype=np.uint32).reshape(-1)
                ibo = self.ctx.buffer(idx.tobytes())
                bufs.append(ibo)
                count = len(idx)
            vao = self.ctx.vertex_array(program.native, content, index_buffer=ibo, index_element_size=4)
        return self._keep(Mesh((vao, bufs), count))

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
        values = check_uniforms(program, uniforms or {})
        textures = check_textures(program, textures)
        mgl = self._mgl
        prog = program.native
        with self._current():
            fbo = framebuffer.native
            fbo.use()
            self.ctx.viewport = (0, 0, framebuffer.width, framebuffer.height)
            if cull == "none":
                self.ctx.disable(mgl.CULL_FACE)
            else:
                self.ctx.enable(mgl.CULL_FACE)
                self.ctx.front_face = "ccw"
                self.ctx.cull_face = cull
            fbo.scissor = None
            for name, v in values.items():
                if name in prog:
                    prog[name].write(v.tobytes())
            for unit, name in enumerate(program.spec.samplers):
                textures[name].native.use(location=unit)
                if name in prog:
                    prog[name].value = unit
            if blend == "additive":
                self.ctx.enable(mgl.BLEND)
                self.ctx.blend_func = mgl.ONE, mgl.ONE
                self.ctx.blend_equation = mgl.FUNC_ADD
            else:
                self.ctx.disable(mgl.BLEND)
            if depth_test:
                self.ctx.enable(mgl.DEPTH_TEST)
                self.ctx.depth_func = "<="
            else:
                self.ctx.disable(mgl.DEPTH_TEST)
            vao, _ = mesh.native
            vao.render(mgl.TRIANGLES, vertices=mesh.count)
            self.ctx.disable(mgl.BLEND | mgl.DEPTH_TEST | mgl.CULL_FACE)

    def read(self, framebuffer, slot=0) -> np.ndarray:
        with self._current():
            raw = framebuffer.native.read(components=4, attachment=slot, dtype="f4")
        return np.frombuffer(raw, np.float32).reshape(framebuffer.height, framebuffer.width, 4).copy()

    def _release_one(self, obj):
        if isinstance(obj, Mesh):
            vao, bufs = obj.native
            vao.release()
            for b in bufs:
                b.release()
        elif isinstance(obj, Framebuffer):
            obj.native.release()
            if obj.depth is not None:
                obj.depth.release()
        elif isinstance(obj, Texture | Program):
            obj.native.release()

    def release(self, *objects):
        with self._current():
            for obj in objects:
                if obj in self._objects:
                    self._objects.remove(obj)
                    self._release_one(obj)

    def close(self):
        if getattr(self, "ctx", None) is None:
            return
        with self._current():
            for obj in reversed(self._objects):
                self._release_one(obj)
            self._objects.clear()
        saved = self._egl.save()
        self.ctx.release()
        self._egl.restore(saved)
        self.ctx = None

"""The machine and the versions the report ran with."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np


def machine_info():
    info = {}
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info["CPU"] = cpu
    try:
        info["cores (usable)"] = f"{len(os.sched_getaffinity(0))} of {os.cpu_count()}"
    except AttributeError:
        info["cores (usable)"] = str(os.cpu_count())
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                info["memory"] = f"{int(line.split()[1]) / 2**20:.1f} GiB"
    except OSError:
        pass
    try:
        info["load average (1, 5, 15 min) at start"] = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        pass
    info["OS"] = platform.platform()
    return info


def versions():
    v = {"python": platform.python_version(), "numpy": np.__version__}
    for mod in ("bpy", "moderngl", "embreex", "matplotlib", "OpenEXR", "igl", "trimesh", "mitsuba"):
        try:
            m = __import__(mod)
        except Exception:
            v[mod] = "not installed"
            continue
        if mod == "bpy":
            v[mod] = m.app.version_string
        else:
            v[mod] = str(getattr(m, "__version__", "?"))
    try:
        # through the host, which puts back the EGL context it found: a bare
        # moderngl.create_context() would leave its own current and break Blender's gpu module
        from ...gpu.hosts.moderngl_host import ModernGLHost

        host = ModernGLHost()
        try:
            v["GL renderer (moderngl, EGL)"] = host.renderer
            v["GL version"] = host.ctx.info.get("GL_VERSION", "?")
        finally:
            host.close()
    except Exception as exc:
        v["GL renderer (moderngl, EGL)"] = f"unavailable ({type(exc).__name__})"
    return v

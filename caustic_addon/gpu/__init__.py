"""GPU layer: one GLSL library (``glsl/``), passes written once against :mod:`.host`, two hosts.

Importing this package imports neither ``gpu`` nor ``moderngl``; :func:`get_host` does, on demand.
"""

from .host import GPUUnavailable, Host, ShaderSpec, get_host, glsl_library

__all__ = ["GPUUnavailable", "Host", "ShaderSpec", "get_host", "glsl_library"]

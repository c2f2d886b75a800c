"""GPU hosts for the tests, made once per process; a host that cannot be made is a skip reason."""

from __future__ import annotations

import pytest

from caustic_addon.gpu.host import GPUUnavailable, get_host

HOST_NAMES = ("moderngl", "blender")
_hosts: dict = {}


def make_host(name):
    """The host ``name``, or a string saying why it is unavailable."""
    if name in _hosts:
        return _hosts[name]
    try:
        if name == "blender":
            try:
                import bpy  # noqa: F401
            except ImportError as e:
                _hosts[name] = f"bpy is not importable: {e}"
                return _hosts[name]
        _hosts[name] = get_host(name)
    except GPUUnavailable as e:
        _hosts[name] = str(e)
    return _hosts[name]


def host_or_skip(name):
    h = make_host(name)
    if isinstance(h, str):
        pytest.skip(f"{name} host unavailable: {h}")
    return h

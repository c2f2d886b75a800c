"""Extension entry point: Blender loads the repository root as the extension package.

The add-on itself lives in the ``caustic_addon`` sub-package, which is also importable on its
own (``python -m caustic_addon``); this module only hands ``register``/``unregister`` on.
"""

from .caustic_addon import register, unregister

__all__ = ["register", "unregister"]

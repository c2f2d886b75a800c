"""Extension entry point: Blender loads the repository root as the extension package.

The add-on itself lives in the ``caustic_addon`` sub-package, which is also importable on its
own (``python -m caustic_addon``); this module only hands ``register``/``unregister`` on.

Imported as a plain module (no parent package) there is nothing to hand on: pytest imports this
file so when the checkout's folder name is not an identifier (a clone into ``mktemp -d``'s
``tmp.XXXX``), and the relative import would fail every test at setup.
"""

if __package__:
    from .caustic_addon import register, unregister

    __all__ = ["register", "unregister"]

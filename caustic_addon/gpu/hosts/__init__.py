"""GPU hosts: thin adapters of :class:`caustic_addon.gpu.host.Host`; no physics in them."""

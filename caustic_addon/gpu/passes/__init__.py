"""GPU passes, each written once against :class:`caustic_addon.gpu.host.Host`."""

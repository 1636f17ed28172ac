"""Engine adapters: one module per engine behind the small interface of :mod:`adapters.base`."""

"""The package version, on the lowest floor: every floor may record it (scene.json,
the deck's header) without importing the package's roof (selfprop/__init__.py)."""

__version__ = "0.1.0"

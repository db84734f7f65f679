"""The package version, importable without the package's public API (no import cycle
through ``lrbo_lib/__init__.py``)."""

__version__ = "0.1.0"

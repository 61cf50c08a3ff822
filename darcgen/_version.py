"""The version, in a module of its own so that every stage can name it without importing the
public API of the package (darcgen/__init__.py), which sits above them all."""

__version__ = "0.1.0"

"""The package's version, in a module that imports nothing (so that any module can name it
without importing the :mod:`harness` facade, whose lazy entry points import every stage)."""

__version__ = "0.1.0"

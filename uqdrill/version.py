"""The installed version of uqdrill (one place; `uqdrill.__version__` re-exports it)."""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("uqdrill")
except _metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+unknown"

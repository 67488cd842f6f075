"""Package version, read from the installed metadata."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("grainpipe")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

"""teletwin: teleoperate a remote robot through a calibrated virtual twin of its site."""

from teletwin.errors import TeletwinError

__all__ = ["TeletwinError", "__version__"]

__version__ = "0.1.0"

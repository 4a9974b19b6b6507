"""Camera models: pinhole + OpenCV distortion, projection, back-projection, mount poses."""

from teletwin.camera.look_at import look_at
from teletwin.camera.pinhole import Camera, Intrinsics, Projection

__all__ = ["Camera", "Intrinsics", "Projection", "look_at"]

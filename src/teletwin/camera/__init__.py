"""Sensor models: pinhole + OpenCV distortion, projection, back-projection, mount poses, and
the Kinect v1 depth-noise model."""

from teletwin.camera.kinect import add_kinect_noise, sigma_z_m, sigma_z_total_m
from teletwin.camera.look_at import look_at
from teletwin.camera.pinhole import Camera, Intrinsics, Projection

__all__ = [
    "Camera",
    "Intrinsics",
    "Projection",
    "add_kinect_noise",
    "look_at",
    "sigma_z_m",
    "sigma_z_total_m",
]

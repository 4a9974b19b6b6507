"""Shared synthetic frames (rendering one costs ~0.3 s, so they are built once per session)."""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.perception.synthetic import SyntheticFrame, render_ball_scene


@pytest.fixture(scope="session")
def frame() -> SyntheticFrame:
    """A red 35 mm ball at 0.8 m with Kinect v1 noise."""
    return render_ball_scene(np.random.default_rng(7), distance_m=0.8)


@pytest.fixture(scope="session")
def clean_frame() -> SyntheticFrame:
    """The same kind of scene without depth noise."""
    return render_ball_scene(np.random.default_rng(8), distance_m=0.7, noise=False)

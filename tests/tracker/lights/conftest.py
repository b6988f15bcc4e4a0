"""The panel found once in the standard test frame, shared by the timing-light tests."""

import pytest

from tests.tracker.lights.scenes import render
from tracker.lights import find_panel


@pytest.fixture(scope="module")
def panel():
    """The panel found in a frame of :data:`~tests.tracker.lights.scenes.CORNERS` at 1.2345 s."""
    return find_panel(render(1.2345, 0.004, seed=1)[0])

from __future__ import annotations

import pytest
from camera_support import require_camera_stack


@pytest.fixture
def camera_stack() -> None:
    require_camera_stack()

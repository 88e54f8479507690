"""The console tests share one server and one browser (headless Debian Chromium, as the
viewer tests): ``mobipulator console`` on the small task, bound to every address (so it needs
its access token), in simulation at 20 x real time."""

from __future__ import annotations

from pathlib import Path

import pytest
from console_support import (
    SMALL_SCENARIO,
    ConsoleServer,
)

#: World seconds per wall second: a run of the small task takes about a second.
SPEED = "20"


@pytest.fixture(scope="package")
def scenario_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("console") / "short-carry.toml"
    path.write_text(SMALL_SCENARIO)
    return path


@pytest.fixture(scope="package")
def server(scenario_file: Path):
    s = ConsoleServer(str(scenario_file), "--sim", "--speed", SPEED, "--host", "0.0.0.0")
    yield s
    # Ctrl-C during a run: the run is stopped first, then the server.
    s.ok("POST", "/api/control", {"action": "take"})
    s.ok("POST", "/api/go", {})
    s.wait_for(lambda: s.status()["robot"] != [0.14, 0.2, 0.0], 30, "the robot moving")
    code, out, err = s.close()
    assert code == 0, err
    assert "console: the run under way was stopped first (stopped: stopped from the console;" in out
    assert out.rstrip().endswith("console: stopped")

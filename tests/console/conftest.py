"""The console tests share one browser per module (headless Debian Chromium, as the viewer
tests) and start their servers in the modules."""

from __future__ import annotations

import pytest
from console_support import CHROMIUM_ARGS, chromium_path, require_tool


@pytest.fixture(scope="module")
def browser():
    path = chromium_path()
    require_tool(path is not None, "chromium (Debian package)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        require_tool(False, "the playwright Python package")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
        yield b
        b.close()

"""Root of the test suite: its folder is on ``sys.path`` (pytest's rootdir conftest), so every
test imports the shared helpers with ``from support import ...`` (tests/support.py)."""

import pytest

from support import CHROMIUM_ARGS, chromium_path, skip_or_fail


@pytest.fixture(scope="session")
def browser():
    """Headless Chromium (the Debian package) through Playwright, one for the whole session:
    Playwright's sync API allows one instance at a time, so the viewer and the console tests
    share it."""
    path = chromium_path()
    if path is None:
        skip_or_fail("chromium (Debian package) not available (make system-deps)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        skip_or_fail("the playwright Python package not available (pip install -e '.[test]')")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
        yield b
        b.close()

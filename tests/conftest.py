"""Root of the test suite: its folder is on ``sys.path`` (pytest's rootdir conftest), so every
test imports the shared helpers with ``from support import ...`` (tests/support.py)."""

# Two commands do all the set-up on a fresh clone (see README):
#   make demo   -- create .venv, install mobipulator, run the main job on the embedded default scenario
#   make test   -- install the system packages the tests need, create .venv, lint, type-check, run pytest
VENV    ?= .venv
PYTHON  ?= python3
BIN     := $(VENV)/bin
OUT     ?= out/demo
# Firmware toolchain + AVR simulator (TOOLCHAIN-NOTES.md), the browser for the replay tests, and
# ffmpeg for the MP4 animation test (optional for users: GIF needs only pillow).
APT_PACKAGES := gcc-avr binutils-avr avr-libc arduino-core-avr libsimavr-dev libsimavr2 \
                chromium chromium-driver ffmpeg valgrind

.PHONY: demo test lint typecheck pytest system-deps venv clean

SOURCES := pyproject.toml setup.py src/mobipulator/planning/_rs_kernel.c \
           src/mobipulator/planning/_motion_kernel.c src/mobipulator/planning/_sheet_kernel.c

# The demo needs the package and its core dependencies only (numpy, matplotlib, scipy): no
# extras, no pip upgrade, no .pyc precompilation of the dependencies (Python compiles what it
# imports), the C kernels at -O1 (setup.py: the planners are as fast, the build 5x quicker).
# The test set-up below installs everything, the kernels at -O3, and counts as this one too.
$(BIN)/.core: $(SOURCES)
	$(PYTHON) -m venv $(VENV)
	MOBIPULATOR_KERNEL_OPT=1 $(BIN)/pip install -q --no-compile --disable-pip-version-check -e .
	touch $@

# pupil-apriltags 1.0.4 (the [camera] extra) builds from source with CMake; CMake 4 accepts its
# CMakeLists only with CMAKE_POLICY_VERSION_MINIMUM.
$(BIN)/.installed: $(SOURCES)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	CMAKE_POLICY_VERSION_MINIMUM=3.5 $(BIN)/pip install -q -e '.[dev]'
	touch $@ $(BIN)/.core

venv: $(BIN)/.installed

demo: $(BIN)/.core
	$(BIN)/mobipulator demo --output $(OUT)

system-deps:
	@missing=$$(for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:" $$missing; \
	  apt-get update -qq && apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	fi

lint: $(BIN)/.installed
	$(BIN)/python tools/no_conflict_markers.py
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(BIN)/.installed
	$(BIN)/mypy

# Both cores: pytest-xdist with one test file per worker at a time (--dist loadfile keeps each
# file's module fixtures, a simulated board or a browser page, in one process).
pytest: $(BIN)/.installed
	$(BIN)/pytest -q -n 2 --dist loadfile

test: system-deps lint typecheck pytest

clean:
	rm -rf $(VENV) out build firmware/build

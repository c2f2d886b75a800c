# The two commands of the README: `make demo` and `make test`. Both set up what is missing first.
VENV ?= .venv
PY := $(VENV)/bin/python

VENV42 ?= .venv42
PY42 := $(VENV42)/bin/python

.PHONY: setup setup42 demo test test42 test-all lint bench validate extension samples flamenco

setup:
	@bash tools/setup.sh

demo: setup
	$(PY) -m caustic_addon

test: setup
	$(PY) -m pytest -q

# The same suite under Blender 4.2 LTS (bpy 4.2.23), the manifest's minimum version.
setup42:
	@VENV=$(VENV42) REQUIREMENTS=requirements-blender42.txt bash tools/setup.sh

test42: setup42
	$(PY42) -m pytest -q

test-all: test test42

# Sample .blend files are written by bpy 4.2 so that Blender 4.2 and later can open them.
samples: setup42
	$(PY42) sample_blends/make_samples.py

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: setup
	$(PY) -m caustic_addon bench all

validate: setup
	$(PY) $$($(PY) -c 'import bpy, os; print(os.path.join(bpy.utils.system_resource("SCRIPTS"), "addons_core", "bl_pkg", "cli", "blender_ext.py"))' 2>/dev/null) validate .

extension: setup
	$(PY) tools/build_extension.py

# Flamenco's Manager and Worker (render farm), built with Go into build/flamenco/ (reused when built).
flamenco: setup
	$(PY) tools/flamenco.py build

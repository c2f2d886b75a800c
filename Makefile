# The two commands of the README: `make demo` and `make test`. Both set up what is missing first.
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: setup demo test lint bench validate extension

setup:
	@bash tools/setup.sh

demo: setup
	$(PY) -m caustic_addon

test: setup
	$(PY) -m pytest -q

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: setup
	$(PY) -m caustic_addon bench curvature

validate: setup
	$(PY) $$($(PY) -c 'import bpy, os; print(os.path.join(os.path.dirname(bpy.__file__), "5.0", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))') validate .

extension: setup
	$(PY) tools/build_extension.py

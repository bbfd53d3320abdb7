# Planelight: one-command setup, demo, tests.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
STAMP  := $(VENV)/.installed

.PHONY: venv demo test clean extension

venv: $(STAMP)

$(STAMP): requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip
	$(PIP) install -r requirements.txt
	touch $(STAMP)

demo: $(STAMP)
	mkdir -p out
	$(PY) bench/demo.py --exr out/demo.exr --png out/demo.png

test: $(STAMP)
	$(PY) -m pytest -q tests

clean:
	rm -rf out dist bench/out

# Bundled wheels (pip download into wheels/) + dist/planelight-<version>.zip,
# built and validated with Blender's own blender_ext.py from the bpy wheel.
extension: $(STAMP)
	$(PY) tools/build_extension.py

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
	$(PY) demo/demo.py --exr out/demo.exr --png out/demo.png

# The suite runs in a shuffled order (pytest-randomly), fixed by TEST_ORDER so
# a run can be repeated; every order must pass (e.g. make test TEST_ORDER=7).
TEST_ORDER ?= 20261215
test: $(STAMP)
	$(PY) -m pytest -q tests --randomly-seed=$(TEST_ORDER)

clean:
	rm -rf out dist bench/out

# Bundled wheels (pip download into wheels/) + dist/planelight-<version>.zip,
# built and validated with Blender's own blender_ext.py from the bpy wheel.
extension: $(STAMP)
	$(PY) tools/build_extension.py

# Speed against accuracy (bench/, issue 4).  references: re-render the committed
# bench/references (a few minutes); chart: quick chart (< 10 min on 2 cores);
# chart-full: every LIGHT variant on a longer ladder.  Output in bench/out/.
.PHONY: chart chart-full references

references: $(STAMP)
	$(PY) bench/references.py

chart: $(STAMP)
	$(PY) bench/chart.py

chart-full: $(STAMP)
	$(PY) bench/chart.py --full

# A real Blender binary, headless (issue 5): Debian 13's blender package in a
# debootstrap chroot cached in .chroot/ (root; ~3 min the first time), the
# zip installed with `blender --command extension install-file`, renders with
# -E PLANELIGHT for PATH and LIGHT compared with bpy.  See tools/test_blender.sh.
.PHONY: test-blender

test-blender: extension
	tools/test_blender.sh

# A real Blender *window* (issue 14): Debian 13's blender under Xvfb (Mesa
# llvmpipe) in make test-blender's chroot (.chroot/trixie-blender, 2-7 min the
# first time, whichever test runs first builds it): Render Properties, F12 mid-way/finished/Esc, the viewport in
# Rendered shading before and after a view change, screenshots in
# out/test-blender-gui/.  See tools/test_blender_gui.sh.
.PHONY: test-blender-gui

test-blender-gui: extension
	tools/test_blender_gui.sh

"""Test setup shared by core and Blender tests.

Core tests import the renderer as the top-level package ``engine`` (the
repository root is put on sys.path), so they never load ``bpy``.  Blender
tests import the whole extension as the package ``planelight`` through a
symlink in a temporary folder, the way Blender imports an installed extension.
"""
import os
import sys
import tempfile

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TESTS = os.path.dirname(os.path.abspath(__file__))
for _p in (REPO, TESTS):          # the core as ``engine``; shared test helpers by name
    if _p not in sys.path:
        sys.path.insert(0, _p)

_PKG_DIR = None


def extension_package_dir():
    """A folder holding a ``planelight`` symlink to the repository."""
    global _PKG_DIR
    if _PKG_DIR is None:
        _PKG_DIR = tempfile.mkdtemp(prefix="planelight_pkg_")
        os.symlink(REPO, os.path.join(_PKG_DIR, "planelight"))
        sys.path.insert(0, _PKG_DIR)
    return _PKG_DIR


@pytest.fixture(scope="session")
def planelight_addon():
    """The extension imported as ``planelight`` and registered in bpy."""
    extension_package_dir()
    import planelight  # noqa: F401
    planelight.register()
    yield planelight
    planelight.unregister()

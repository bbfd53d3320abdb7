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


def pytest_addoption(parser, pluginmanager):
    """Keep tests/pytest.ini's ``timeout`` and the ``timeout`` mark valid when
    pytest-timeout is not installed (then they have no effect)."""
    if not pluginmanager.hasplugin("timeout"):
        parser.addini("timeout", "per-test timeout (needs pytest-timeout)", default="0")


def pytest_configure(config):
    if not config.pluginmanager.hasplugin("timeout"):
        config.addinivalue_line("markers", "timeout(seconds): per-test timeout "
                                "(active with pytest-timeout)")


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


@pytest.fixture(autouse=True)
def _in_process_when_patched(request):
    """Tests that patch a module with ``monkeypatch`` patch this process only: a
    worker process would not see the patch, so those tests render on threads
    (PLANELIGHT_WORKERS=threads, engine/core/renderer.py).  Every other render runs
    on worker processes, as in Blender."""
    if "monkeypatch" in request.fixturenames:
        request.getfixturevalue("monkeypatch").setenv("PLANELIGHT_WORKERS", "threads")
    yield

"""Blender UI of Planelight: the ``scene.planelight`` settings and the panels.

Import order (never cycles): ``properties`` (needs only engine.core.settings) <
``panels`` (needs the property names).
"""
from . import properties, panels  # noqa: F401


def register():
    properties.register()
    panels.register()


def unregister():
    panels.unregister()
    properties.unregister()

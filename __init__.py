"""Planelight: a Blender render engine that traces light from the environment
map with plane sampling (see DESIGN.md).

Blender imports this package under a name it chooses (for example
``bl_ext.user_default.planelight``), so everything inside uses relative
imports.  Import order, which never cycles: engine.core.settings / scene_data <
ui.properties < engine.export < engine.render_engine < ui.panels.
"""
from . import ui
from .engine import render_engine


def register():
    ui.properties.register()
    render_engine.register()
    ui.panels.register()


def unregister():
    ui.panels.unregister()
    render_engine.unregister()
    ui.properties.unregister()

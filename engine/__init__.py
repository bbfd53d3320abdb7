"""Planelight's renderer.  The core modules here use numpy and embreex only;
``render_engine.py`` and ``export.py`` are the two that touch ``bpy``."""

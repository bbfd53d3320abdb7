"""Planelight's renderer.  ``core/`` holds the bpy-free renderer (numpy and
embreex only, importable in a plain Python process); the modules beside it
are the Blender side: ``export.py`` reads the depsgraph, ``render_engine.py``
is the RenderEngine, ``viewport.py`` its Rendered viewport."""

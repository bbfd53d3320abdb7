"""Planelight's core: the renderer in numpy and embreex, with no bpy.

Every module in this package runs in a plain Python process (the worker
processes load it under the top-level name ``planelight_core``), so nothing
here may import ``bpy``, ``gpu`` or the modules beside this package
(``engine/export.py``, ``engine/render_engine.py``, ``engine/viewport.py``),
which are the Blender side.  Imports inside the package are relative."""

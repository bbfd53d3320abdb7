"""Scenes built by code with bpy: the one scene builder of the repository.

Used by the bench suite (``bench/scenes.py``), the demo (``demo/demo.py``),
the Blender tests (``tests/blender/bl_scene.py``) and the real-Blender test
(``tools/bl_make_scene.py``, run by Debian's Blender 4.3 inside the chroot of
``make test-blender``, which copies this folder next to it).  It is a
development tool, not part of the extension: the manifest keeps it out of
the zip.

- ``maps``: equirectangular environment pixels made with numpy (no bpy), and
  the bench's cached EXR copies of them;
- ``primitives``: an empty file, output settings, camera, meshes (UV sphere,
  box, plane, ico sphere, cylinder), single-BSDF node materials, worlds
  (colour or environment texture, optional Mapping node), images from pixels;
- ``recipes``: whole scenes: the ten bench scenes (``BENCH``), the demo
  (``demo``) and the real-Blender test scene (``blender_check``).

Works in the bpy module (5.0) and in Blender 4.3 (Python 3.13): where the two
differ, ``primitives`` branches on ``bpy.app.version`` and says why.
Import with the folder that holds ``scenekit/`` on ``sys.path``.
"""

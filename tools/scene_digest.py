#!/usr/bin/env python3
"""Digests of the bench scenes as the exporter sees them, to tell whether a
change of the scene builder changed a scene (and so made the committed
references in bench/references/ stale).

For each scene of ``bench/scenes.py``: build it at the reference size
(160 x 120), export it (``engine.export``), and print one SHA-256 over every
array and value of the SceneData (vertices, triangles, normals, materials,
camera, environment pixels and mapping, warnings), with the triangle count.
The procedural maps are written into a fresh temporary cache, so a stale
cache file cannot hide a changed map.

    .venv/bin/python tools/scene_digest.py [--repo DIR] [--scenes a,b] [--size 160x120]

``--repo`` digests another copy of the tree (e.g. ``mkdir /tmp/base && git
archive <commit> | tar -x -C /tmp/base``) with the same bpy: equal lines
mean equal scenes, bit for bit.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import os
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _feed(h, obj) -> None:
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            h.update(f.name.encode())
            _feed(h, getattr(obj, f.name))
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    elif isinstance(obj, (list, tuple)):
        h.update(f"[{len(obj)}".encode())
        for x in obj:
            _feed(h, x)
    else:
        h.update(repr(obj).encode())


def digest(scene_data) -> str:
    """SHA-256 of a SceneData (or any nest of dataclasses, arrays, lists, values)."""
    h = hashlib.sha256()
    _feed(h, scene_data)
    return h.hexdigest()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repo", default=ROOT, help="checkout whose bench/scenes.py to digest")
    ap.add_argument("--scenes", default="", help="comma-separated names (default: all)")
    ap.add_argument("--size", default="160x120")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    os.environ["PLANELIGHT_BENCH_CACHE"] = tempfile.mkdtemp(prefix="planelight_digest_")
    sys.path.insert(0, os.path.abspath(args.repo))
    from bench import scenes
    names = [n for n in args.scenes.split(",") if n] or scenes.NAMES
    print(f"# {os.path.abspath(args.repo)} ({os.path.dirname(scenes.__file__)}), {w}x{h}",
          flush=True)
    for name in names:
        sd = scenes.export(name, w, h)
        print(f"{name:10s} {sd.num_triangles:6d} triangles  {digest(sd)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

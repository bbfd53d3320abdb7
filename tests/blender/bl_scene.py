"""Scene builders and render helpers shared by the Blender tests (bpy module).

Every test starts from an empty factory file (``fresh()``), builds exactly
what it needs by code (``scenekit``, the repository's one scene builder), and
reads renders back through an EXR file, the way a user would get them out of
Blender.
"""
import os
import tempfile

import numpy as np

import bpy

from scenekit import maps
from scenekit import primitives as P

ENV_W, ENV_H = 64, 32

# The scene builder of the whole repository, under the names the tests use.
add_camera = P.camera
add_uv_sphere = P.uv_sphere
_mesh_object = P.mesh
material = P.material
assign = P.assign
world_color = P.world_color
world_image = P.world_image


def fresh(width=48, height=36, engine="PLANELIGHT"):
    """An empty scene with a render size and linear EXR output; the add-on stays registered."""
    return P.new_scene(width, height, engine=engine)


def add_cube(scene, name="Cube", location=(0, 0, 0), size=1.0, smooth=False):
    """A cube of half side ``size``."""
    return P.box(scene, name, location, half=size, smooth=smooth)


def add_open_box(scene, name="Room", half=1.0):
    """A cube of half-size ``half`` around the origin without its top (+Z)
    face: a room open to the sky, where light bounces between the walls."""
    ob = add_cube(scene, name, size=half)
    me = ob.data
    # drop the +Z face (index 1 in add_cube's face order)
    verts = [tuple(v.co) for v in me.vertices]
    faces = [tuple(p.vertices) for p in me.polygons if p.index != 1]
    me.clear_geometry()
    me.from_pydata(verts, [], faces)
    me.update()
    return ob


def add_plane(scene, name="Ground", size=10.0, z=0.0):
    """A horizontal square of half side ``size``."""
    return P.plane(scene, name, half=size, z=z)


def synthetic_env_image(name="env", w=ENV_W, h=ENV_H):
    """``scenekit.maps.asymmetric_map`` as a packed image (no file): red grows
    left to right, green from the bottom row to the top row, blue is a bump
    around the +Y direction, so any flip or rotation shows.
    Returns (image, pixels (h, w, 3) with row 0 at the TOP).
    """
    rgb = maps.asymmetric_map(w, h)
    return P.image_from_pixels(name, rgb), rgb


# ---------------------------------------------------------------------------
# rendering

def _read_render_result(scene):
    from planelight.engine.core.exr_io import read_exr
    path = os.path.join(tempfile.mkdtemp(prefix="pl_render_"), "render.exr")
    bpy.data.images["Render Result"].save_render(path, scene=scene)
    return read_exr(path), path


def render_planelight(scene, samples=16, seed=0, max_bounces=8, method="PATH"):
    """(H, W, 3) float32 linear, row 0 bottom."""
    scene.render.engine = "PLANELIGHT"
    pl = scene.planelight
    pl.samples, pl.seed, pl.max_bounces, pl.method = samples, seed, max_bounces, method
    pl.time_limit = 0.0
    bpy.ops.render.render()
    return _read_render_result(scene)[0]


def setup_cycles(scene, samples=64, seed=0, max_bounces=8):
    """Cycles as the bench compares with it (one definition, bench/references.py),
    plus a small world importance map for the tiny test maps."""
    from bench.references import cycles_setup
    cycles_setup(scene, samples, seed, max_bounces)
    if scene.world is not None:
        # Cycles builds its world importance map at this resolution on every
        # render (2.6 s at the default 1024); the test maps are 64 x 32.
        scene.world.cycles.sampling_method = "MANUAL"
        scene.world.cycles.sample_map_resolution = 64


def render_cycles(scene, samples=64, seed=0, max_bounces=8):
    setup_cycles(scene, samples, seed, max_bounces)
    bpy.ops.render.render()
    return _read_render_result(scene)[0]


# ---------------------------------------------------------------------------
# statistics (DESIGN.md sec. 8)

def region_means(img, ny=3, nx=4):
    """(ny, nx, 3) means over a grid of regions of an (H, W, 3) image."""
    H, W = img.shape[:2]
    ys = np.linspace(0, H, ny + 1).astype(int)
    xs = np.linspace(0, W, nx + 1).astype(int)
    return np.array([[img[ys[i]:ys[i + 1], xs[j]:xs[j + 1]].reshape(-1, 3).mean(0)
                      for j in range(nx)] for i in range(ny)])


def mean_and_se(images, ny=3, nx=4):
    """Region means over K independent renders and their standard errors.

    The standard error of a region mean is pooled from the per-pixel sample
    variances across the K renders, se^2 = sum_p s_p^2 / (N^2 K) over the N
    pixels of the region: pixels are independent within a render (checked:
    this agrees with the spread of the K region means, ratio 1.0-1.1), and
    with N (K - 1) degrees of freedom instead of K - 1 the 4-sigma test does
    not flake with K = 4..6.
    """
    x = np.stack([np.asarray(im, np.float64) for im in images])   # (K, H, W, 3)
    k, H, W = x.shape[:3]
    m, v = x.mean(0), x.var(0, ddof=1)
    ys = np.linspace(0, H, ny + 1).astype(int)
    xs = np.linspace(0, W, nx + 1).astype(int)
    mean = np.empty((ny, nx, 3))
    se = np.empty((ny, nx, 3))
    for i in range(ny):
        for j in range(nx):
            blk = (slice(ys[i], ys[i + 1]), slice(xs[j], xs[j + 1]))
            n = m[blk].shape[0] * m[blk].shape[1]
            mean[i, j] = m[blk].reshape(-1, 3).mean(0)
            se[i, j] = np.sqrt(v[blk].reshape(-1, 3).sum(0) / (n * n * k))
    return mean, se


# Cycles and Planelight filter the environment texture in slightly different
# float arithmetic: on the background alone (no noise to speak of) region means
# differ by at most 0.07 % (measured).  Regions that show only background have
# a standard error near zero, so the z-test gets an error floor of 0.2 % of the
# region mean; the deliberately wrong estimators miss by 5 % or more.
REL_FLOOR = 2e-3


def agreement(a_images, b_images, ny=3, nx=4, rel_floor=REL_FLOOR):
    """z-scores |a - b| / sqrt(se_a^2 + se_b^2 + (rel_floor * b)^2) per region
    and channel (DESIGN.md sec. 8; pass when all are below 4)."""
    ma, sa = mean_and_se(a_images, ny, nx)
    mb, sb = mean_and_se(b_images, ny, nx)
    se = np.sqrt(sa ** 2 + sb ** 2 + (rel_floor * np.abs(mb)) ** 2)
    return np.abs(ma - mb) / np.maximum(se, 1e-12), ma, mb, se


def assert_clean_render(img=None):
    """The last Planelight render counted no NaN/Inf camera sample, light splat
    or pixel (``render_engine.LAST_STATS``), and ``img`` is finite.  A finite
    image alone proves nothing: the core drops non-finite estimates."""
    from planelight.engine.render_engine import LAST_STATS
    from stats import assert_clean
    assert_clean(dict(LAST_STATS), image=img)

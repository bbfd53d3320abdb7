"""Rendered viewport shading without a window (bpy module, issue 14).

A fake region / region_data / space_data carry real ``mathutils`` matrices
made by Blender (``calc_matrix_camera``), so the view -> camera conversion is
checked against Blender's own ``bpy_extras.view3d_utils`` (perspective,
orthographic) and against an F12 render (the camera view with a render
border); the engine side runs through ``ViewportMixin`` on a stand-in engine
whose drawing is recorded instead of sent to the GPU.
"""
import gc
import threading
import time
import weakref

import numpy as np
import pytest

import bpy
from mathutils import Matrix, Vector

import bl_scene as S


@pytest.fixture
def vp(planelight_addon):
    return planelight_addon.engine.viewport


class Region:
    def __init__(self, w, h):
        self.width, self.height = w, h


class RegionData:
    def __init__(self, window, view, mode="PERSP"):
        self.window_matrix = Matrix(window)
        self.view_matrix = Matrix(view)
        self.view_perspective = mode
        self.is_perspective = mode != "ORTHO" and abs(self.window_matrix[3][3]) < 1e-9

    @property
    def perspective_matrix(self):
        return self.window_matrix @ self.view_matrix


class Space:
    use_render_border = False
    render_border_min_x = render_border_min_y = 0.0
    render_border_max_x = render_border_max_y = 1.0


class Context:
    def __init__(self, region, rv3d, space=None):
        self.region, self.region_data, self.space_data = region, rv3d, space or Space()


def scene_with_ball(width=48, height=36, color=(0.8, 0.2, 0.2)):
    scene = S.fresh(width, height)
    S.add_camera(scene, (0.5, -6, 2), (0, 0, 0.6))
    S.world_color(scene, (0.6, 0.7, 0.9), 1.0)
    S.assign(S.add_plane(scene, size=4), S.material("Ground", "DIFFUSE", (0.5, 0.5, 0.5)))
    S.assign(S.add_uv_sphere(scene, "Ball", (0, 0, 0.8), 0.8, 16, 8),
             S.material("Red", "DIFFUSE", color))
    return scene


def camera_view(scene, W, H, zoom=1.0, offset=(0.0, 0.0), mode="CAMERA"):
    """Region data of a view through the scene camera, as Blender builds it:
    the camera's projection for the region, scaled and moved in ndc by the
    view's zoom and offset."""
    dg = bpy.context.evaluated_depsgraph_get()
    cam = scene.camera.evaluated_get(dg)
    P = cam.calc_matrix_camera(dg, x=W, y=H)
    Z = Matrix(((zoom, 0, 0, offset[0]), (0, zoom, 0, offset[1]), (0, 0, 1, 0), (0, 0, 0, 1)))
    return RegionData(Z @ P, cam.matrix_world.inverted(), mode)


def ortho_view(scene, W, H, scale=6.0, clip_end=100.0):
    """An orthographic viewport: clip range [-clip_end/2, clip_end/2] around the view point."""
    n, f = -clip_end / 2, clip_end / 2
    sx, sy = (scale, scale * H / W) if W >= H else (scale * W / H, scale)
    P = Matrix(((2 / sx, 0, 0, 0), (0, 2 / sy, 0, 0), (0, 0, -2 / (f - n), -(f + n) / (f - n)),
                (0, 0, 0, 1)))
    view = scene.camera.matrix_world.inverted()
    return RegionData(P, view, "ORTHO")


@pytest.mark.parametrize("mode", ["PERSP", "ORTHO"])
def test_view_camera_matches_view3d_utils(vp, mode):
    from bpy_extras import view3d_utils as v3u
    from planelight.engine.core.camera import Camera
    scene = scene_with_ball()
    W, H = 320, 180
    region = Region(W, H)
    rv3d = camera_view(scene, W, H, mode="PERSP") if mode == "PERSP" else ortho_view(scene, W, H)
    data, rect = vp.view_camera(region, rv3d, Space(), scene)
    assert rect == (0, 0, W, H) and (data.width, data.height) == (W, H)
    cam = Camera(data)
    assert cam.orthographic == (mode == "ORTHO")
    rng = np.random.default_rng(4)
    px, py = rng.uniform(0, W, 40), rng.uniform(0, H, 40)
    o, d = cam.generate_rays(px, py)
    for k in range(40):
        want_d = v3u.region_2d_to_vector_3d(region, rv3d, (px[k], py[k]))
        want_o = v3u.region_2d_to_origin_3d(region, rv3d, (px[k], py[k]))
        np.testing.assert_allclose(d[k], want_d, atol=1e-5)
        if mode == "ORTHO":              # both on the near plane (ndc z = -1)
            np.testing.assert_allclose(o[k], want_o, atol=1e-3)
        else:
            np.testing.assert_allclose(o[k], want_o, atol=1e-5)
    pts = rng.uniform([-2, -2, 0], [2, 2, 2], (40, 3))
    pix, ok, _, _, _ = cam.project(pts)
    for p, k, inside in zip(pts, pix, ok):
        xy = v3u.location_3d_to_region_2d(region, rv3d, Vector(p))
        if 0.01 < xy.x < W - 0.01 and 0.01 < xy.y < H - 0.01:
            assert inside and k == int(xy.y) * W + int(xy.x)


def test_camera_view_border_matches_the_f12_border(vp):
    """Camera view, zoomed out and moved, with Render Region: the viewport
    renders just the border, through the same rays as F12 does."""
    from planelight.engine.core.camera import Camera
    from planelight.engine.export import export_camera
    scene = scene_with_ball(48, 36)
    r = scene.render
    r.use_border = True
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = 0.2, 0.7, 0.25, 0.9
    W, H = 400, 300                          # same aspect as the render
    rv3d = camera_view(scene, W, H, zoom=0.8, offset=(0.1, -0.05))
    data, rect = vp.view_camera(Region(W, H), rv3d, Space(), scene)
    # the frame spans ndc (0.1 - 0.8, 0.1 + 0.8) x (-0.05 - 0.8, -0.05 + 0.8)
    fx0, fx1 = (0.1 - 0.8 + 1) / 2 * W, (0.1 + 0.8 + 1) / 2 * W
    fy0, fy1 = (-0.85 + 1) / 2 * H, (0.75 + 1) / 2 * H
    want = (fx0 + 0.2 * (fx1 - fx0), fy0 + 0.25 * (fy1 - fy0),
            fx0 + 0.7 * (fx1 - fx0), fy0 + 0.9 * (fy1 - fy0))
    assert all(abs(a - b) <= 1.0 for a, b in zip(rect, want)), (rect, want)
    view = Camera(data)
    f12 = Camera(export_camera(bpy.context.evaluated_depsgraph_get(), scene))
    # the same world point lands at the same place of the border in both
    pts = np.random.default_rng(5).uniform([-2, -2, 0], [2, 2, 2], (60, 3))
    x0, y0, x1, y1 = rect
    v_ndc = ndc_of(view, pts)
    f_ndc = ndc_of(f12, pts)
    # F12 ndc -> position in the border (0..1), then -> region pixels
    bx = ((f_ndc[:, 0] + 1) / 2 - 0.2) / 0.5
    by = ((f_ndc[:, 1] + 1) / 2 - 0.25) / 0.65
    # viewport ndc -> region pixels, -> position in the (pixel-snapped) rect
    vx = ((v_ndc[:, 0] + 1) / 2 * (x1 - x0) + x0 - want[0]) / (want[2] - want[0])
    vy = ((v_ndc[:, 1] + 1) / 2 * (y1 - y0) + y0 - want[1]) / (want[3] - want[1])
    np.testing.assert_allclose(vx, bx, atol=1e-5)
    np.testing.assert_allclose(vy, by, atol=1e-5)


def ndc_of(cam, pts):
    pc = (pts - cam.origin) @ cam.R
    clip = np.c_[pc, np.ones(len(pc))] @ cam.P.T
    return clip[:, :2] / clip[:, 3:4]


# ---------------------------------------------------------------------------
# the engine side: restart logic, thread lifecycle, freeing

class FakeDepsgraph:
    """The real evaluated depsgraph, with the ``updates`` a test names."""

    def __init__(self, updates=()):
        self._dg = bpy.context.evaluated_depsgraph_get()
        self.updates = list(updates)

    def __getattr__(self, name):
        return getattr(self._dg, name)


class Update:
    def __init__(self, id, geometry=False, transform=False):
        self.id, self.is_updated_geometry, self.is_updated_transform = id, geometry, transform
        self.is_updated_shading = not (geometry or transform)


def make_engine(vp):
    class FakeEngine(vp.ViewportMixin):
        """Stands in for the RenderEngine: counts redraws, records draws."""

        def __init__(self):
            self.redraws = 0
            self.drawn = []
            self.stats = ""

        def tag_redraw(self):
            self.redraws += 1

        def update_stats(self, a, b):
            self.stats = b

        def _vp_draw_frame(self, scene, frame):
            self.drawn.append(frame)
    return FakeEngine()


def wait_for(pred, timeout=60.0):
    t = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > t:
            raise AssertionError("timed out waiting")
        time.sleep(0.01)


def finished(s, n):
    return lambda: s.jobs_finished >= n and not s.busy


def test_progressive_restart_and_bvh_reuse(vp):
    scene = scene_with_ball(48, 36)
    scene.planelight.preview_samples = 3
    W, H = 400, 300                          # 120k pixels: refines 1/2 -> 1
    ctx = Context(Region(W, H), camera_view(scene, W, H, zoom=0.9))
    eng = make_engine(vp)
    eng.view_update(ctx, FakeDepsgraph())
    s = eng._vp_session()
    wait_for(finished(s, 1))
    eng.view_draw(ctx, FakeDepsgraph())
    f = s.frame()
    assert f.divisor == 1 and f.samples == 3 and f.rgba.shape == (H, W, 4)
    assert eng.drawn and eng.drawn[-1] is f and "Sample 3/3" in eng.stats
    stages = [e for _, e in s.events if " done: " in e]
    assert [x.split(" ")[2] for x in stages] == ["1/2", "1/1"], stages
    assert eng.redraws >= 3 and s.bvh_builds == 1
    first_mean = f.rgba[..., :3].mean()

    # a view change (orbit) restarts from view_draw, keeps the BVH
    gen = s.generation
    ctx.region_data.view_matrix = Matrix.Rotation(0.2, 4, "Y") @ ctx.region_data.view_matrix
    eng.view_draw(ctx, FakeDepsgraph())
    assert s.generation == gen + 1
    wait_for(finished(s, 2))
    assert s.bvh_builds == 1 and s.frame().generation == gen + 1
    # drawing an unchanged view does not restart
    eng.view_draw(ctx, FakeDepsgraph())
    assert s.generation == gen + 1

    # a material edit: restart, same BVH, a different picture
    mat = bpy.data.materials["Red"]
    mat.node_tree.nodes["Diffuse BSDF"].inputs["Color"].default_value = (0.1, 0.9, 0.1, 1)
    eng.view_update(ctx, FakeDepsgraph([Update(mat)]))
    wait_for(finished(s, 3))
    assert s.bvh_builds == 1
    # moving an object: the BVH is rebuilt
    ball = scene.objects["Ball"]
    ball.location.x += 0.5
    bpy.context.view_layer.update()
    eng.view_update(ctx, FakeDepsgraph([Update(ball, transform=True)]))
    wait_for(finished(s, 4))
    assert s.bvh_builds == 2
    # a geometry flag without any change of the triangles keeps the BVH
    eng.view_update(ctx, FakeDepsgraph([Update(ball.data, geometry=True)]))
    wait_for(finished(s, 5))
    assert s.bvh_builds == 2
    assert s.frame().rgba[..., :3].mean() != first_mean
    eng._vp_free()
    assert not s.alive


def test_restart_cancels_the_running_job_promptly(vp):
    scene = scene_with_ball(48, 36)
    scene.planelight.preview_samples = 500
    W, H = 320, 240
    ctx = Context(Region(W, H), camera_view(scene, W, H))
    eng = make_engine(vp)
    eng.view_update(ctx, FakeDepsgraph())
    s = eng._vp_session()
    wait_for(lambda: s.frame() is not None and s.frame().divisor == 1)
    ctx.region_data.view_matrix = Matrix.Translation((0.1, 0, 0)) @ ctx.region_data.view_matrix
    eng.view_draw(ctx, FakeDepsgraph())
    wait_for(lambda: any("cancelled generation 1" in e for _, e in s.events))
    wait_for(lambda: s.frame() is not None and s.frame().generation == 2)
    assert s.jobs_started == 2 and s.jobs_finished == 0
    eng._vp_free()
    assert not s.alive and s.frame() is None and s.scene is None and s._accel is None


def test_freeing_the_engine_stops_its_thread(vp):
    """Blender frees the engine when Rendered shading ends or the engine changes:
    the worker holds no reference to it, so __del__ runs and stops the thread."""
    scene = scene_with_ball(48, 36)
    scene.planelight.preview_samples = 500
    ctx = Context(Region(160, 120), camera_view(scene, 160, 120))
    eng = make_engine(vp)
    eng.view_update(ctx, FakeDepsgraph())
    s = eng._vp_session()
    wait_for(lambda: s.frame() is not None)
    ref = weakref.ref(eng)
    del eng
    gc.collect()
    assert ref() is None
    assert not s.alive and s.scene is None and s not in vp._SESSIONS


def test_unregister_and_loading_a_file_stop_every_viewport(vp):
    scene = scene_with_ball(48, 36)
    scene.planelight.preview_samples = 500
    engines = [make_engine(vp) for _ in range(2)]
    ctx = Context(Region(160, 120), camera_view(scene, 160, 120))
    for e in engines:
        e.view_update(ctx, FakeDepsgraph())
    sessions = [e._vp_session() for e in engines]
    wait_for(lambda: all(s.frame() is not None for s in sessions))
    vp.unregister()
    try:
        assert not any(s.alive for s in sessions) and not list(vp._SESSIONS)
    finally:
        vp.register()
    e = make_engine(vp)
    e.view_update(ctx, FakeDepsgraph())
    s = e._vp_session()
    wait_for(lambda: s.frame() is not None)
    bpy.ops.wm.read_factory_settings(use_empty=True)        # load_pre
    assert not s.alive
    assert not [t for t in threading.enumerate() if t.name == "planelight-viewport"]


# ---------------------------------------------------------------------------
# the viewport's image is the F12 image of the same view (statistical)

K = 6
SAMPLES = 8


def viewport_images(vp, scene, offset_pixels=0.0):
    """K viewport renders of the camera view with the region the render's
    size; ``offset_pixels`` moves the view sideways by that many pixels: the
    deliberately wrong view -> camera conversion."""
    W, H = scene.render.resolution_x, scene.render.resolution_y
    out = []
    for k in range(K):
        scene.planelight.seed = 100 + k
        scene.planelight.preview_samples = SAMPLES
        ctx = Context(Region(W, H), camera_view(scene, W, H, offset=(2 * offset_pixels / W, 0)))
        eng = make_engine(vp)
        eng.view_update(ctx, FakeDepsgraph())
        s = eng._vp_session()
        wait_for(finished(s, 1))
        out.append(s.frame().rgba[..., :3].astype(np.float64))
        eng._vp_free()
    return np.stack(out)


def test_viewport_matches_f12_and_a_shifted_view_fails(vp):
    scene = scene_with_ball(48, 36)
    f12 = []
    for k in range(K):
        f12.append(S.render_planelight(scene, samples=SAMPLES, seed=200 + k).astype(np.float64))
    f12 = np.stack(f12)
    good = viewport_images(vp, scene)
    wrong = viewport_images(vp, scene, offset_pixels=0.5)

    def z(a, b):
        ra = np.stack([S.region_means(i) for i in a])
        rb = np.stack([S.region_means(i) for i in b])
        se = np.sqrt(ra.var(0, ddof=1) / K + rb.var(0, ddof=1) / K)
        return np.abs(ra.mean(0) - rb.mean(0)) / np.maximum(se, 1e-12)
    zg, zw = z(good, f12), z(wrong, f12)
    print(f"viewport vs F12: max z {zg.max():.2f}; view 0.5 px off: max z {zw.max():.2f}")
    assert zg.max() < 4, zg
    assert zw.max() > 4, zw

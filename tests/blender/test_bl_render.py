"""Rendering through Blender: ``bpy.ops.render.render()`` with the PLANELIGHT
engine fills the Combined pass, shows progress, cancels, and survives bad input."""
import numpy as np
import pytest

import bpy

import bl_scene as S



def _core(pl, name):
    """The extension's core module ``name``, imported if no render has yet
    (the renderer is imported lazily): order-independent."""
    import importlib
    return importlib.import_module(f"{pl.__name__}.engine.core.{name}")

@pytest.fixture
def pl(planelight_addon):
    return planelight_addon


@pytest.fixture
def engine_module(pl):
    return pl.engine.render_engine


def simple_scene(width=48, height=36, pct=100):
    scene = S.fresh(width, height)
    scene.render.resolution_percentage = pct
    S.add_camera(scene, (0, -6, 2), (0, 0, 0.6))
    img, _ = S.synthetic_env_image()
    S.world_image(scene, img)
    S.assign(S.add_plane(scene, size=4), S.material("Ground", "DIFFUSE", (0.5, 0.5, 0.5)))
    S.assign(S.add_uv_sphere(scene, "Ball", (0, 0, 0.8), 0.8),
             S.material("Red", "DIFFUSE", (0.8, 0.2, 0.2)))
    return scene


def test_render_fills_combined(engine_module):
    import OpenEXR
    scene = simple_scene(60, 40, pct=50)                  # 30 x 20 pixels
    img = S.render_planelight(scene, samples=8, seed=1)
    assert img.shape == (20, 30, 3)
    S.assert_clean_render(img)
    assert img.min() >= 0 and img.mean() > 0.05
    # the red ball is in the middle, redder than the rest
    mid = img[8:12, 13:17].mean((0, 1))
    assert mid[0] > 1.5 * mid[1]
    st = engine_module.LAST_STATS
    assert st["passes"] == 8 and st["cancelled"] is False and st["samples_per_pixel"] == 8
    assert not [r for r in engine_module.LAST_REPORTS if r[0] == "ERROR"]
    # statistics go into the render metadata (stamp fields land in the EXR header)
    _, path = S._read_render_result(scene)
    header = OpenEXR.File(path).header()
    assert header.get("planelight.passes") == "8", sorted(header)
    assert "planelight.rays_per_second" in header and "planelight.embree_share" in header


def test_progressive_updates_and_progress(pl, engine_module, monkeypatch):
    scene = simple_scene()
    frames = []
    real = engine_module._rgba

    def spy(image, w, h):
        frames.append(np.array(image, np.float32).mean())
        return real(image, w, h)
    monkeypatch.setattr(engine_module, "_rgba", spy)
    monkeypatch.setattr(engine_module, "UPDATE_INTERVAL", 0.0)
    # MIN_JOBS jobs of PASSES_PER_JOB passes (fewer passes make smaller groups)
    jobs = _core(pl, "renderer").MIN_JOBS
    S.render_planelight(scene, samples=jobs * PASSES_PER_JOB)
    # one update per job (running estimate; a job: PASSES_PER_JOB passes) and the final write
    assert len(frames) == jobs + 1
    assert all(np.isfinite(frames))


@pytest.mark.parametrize("crop", [True, False])
def test_render_region_is_cut_from_the_frame(pl, crop):
    scene = simple_scene(48, 36)
    full = S.render_planelight(scene, samples=2, seed=3)
    r = scene.render
    r.use_border, r.use_crop_to_border = True, crop
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = 0.25, 0.75, 0.12, 0.6
    part = S.render_planelight(scene, samples=2, seed=3)
    x0, x1, y0, y1 = 12, 36, 4, 21          # Blender truncates fraction x size
    if crop:
        assert part.shape == (y1 - y0, x1 - x0, 3)
        assert np.array_equal(part, full[y0:y1, x0:x1])
    else:
        assert part.shape == full.shape
        assert np.array_equal(part[y0:y1, x0:x1], full[y0:y1, x0:x1])
        outside = part.copy()
        outside[y0:y1, x0:x1] = 0
        assert outside.max() == 0


def test_same_seed_same_image_any_thread_count(pl):
    scene = simple_scene(24, 18)
    scene.planelight.threads = 1
    a = S.render_planelight(scene, samples=4, seed=7)
    scene.planelight.threads = 2
    b = S.render_planelight(scene, samples=4, seed=7)
    c = S.render_planelight(scene, samples=4, seed=8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    for threads in (3, 4):                       # more workers than this machine's 2 cores
        scene.planelight.threads = threads
        d = S.render_planelight(scene, samples=4, seed=7)
        st = pl.engine.render_engine.LAST_STATS
        assert st["threads"] == threads and st["passes"] == 4 and st["cancelled"] is False
        assert np.array_equal(a, d), threads


class FakeClock:
    """Replaces the core's clock in a render through Blender: ``t`` advances by
    ``step`` fake seconds each time the core accumulates a batch (its progress
    callback), so time limits and "Esc after half a second" are counted in
    batches, not measured on a shared machine."""

    def __init__(self, monkeypatch, pl, step):
        self.t, self.step, self.batches = 0.0, step, 0
        renderer = _core(pl, "renderer")
        real_render = renderer.render
        clock = self

        def core_render(*a, **k):
            user_progress = k.get("progress")

            def progress(fraction, line):
                clock.batches += 1
                clock.t += clock.step
                if user_progress is not None:
                    user_progress(fraction, line)
            k["progress"], k["clock"] = progress, clock
            return real_render(*a, **k)
        monkeypatch.setattr(renderer, "render", core_render)

    def __call__(self):
        return self.t


# simple_scene(): 48 x 36 = 1728 pixels, under renderer.MIN_BATCH_PIXELS: 1 batch a
# pass, and a job of 8 whole passes (renderer.pass_group, MAX_PASS_GROUP)
PASSES_PER_JOB = 8


@pytest.mark.timeout(300)
def test_escape_cancels_quickly_with_valid_partial_image(pl, engine_module, monkeypatch):
    scene = simple_scene()
    clock = FakeClock(monkeypatch, pl, step=0.125)             # Esc once 4 batches are in
    asked = {"n": 0, "batches_at_esc": None}

    def esc_after_half_a_second(self):
        asked["n"] += 1
        if clock.t >= 0.5 and asked["batches_at_esc"] is None:
            asked["batches_at_esc"] = clock.batches
        return clock.t >= 0.5
    monkeypatch.setattr(engine_module.PlanelightRenderEngine, "cancel_requested",
                        esc_after_half_a_second)
    img = S.render_planelight(scene, samples=100000)
    workers = scene.planelight.to_render_settings().worker_count()
    st = engine_module.LAST_STATS
    assert st["cancelled"] is True and asked["batches_at_esc"] == 4
    # Esc honoured: only the batches already in flight (2 x workers) end after it
    assert clock.batches - asked["batches_at_esc"] <= 2 * workers, (clock.batches, asked)
    assert st["passes"] == 4 * PASSES_PER_JOB               # passes completed before Esc
    S.assert_clean_render(img)
    assert img.mean() > 0.05                                # the partial image is kept
    assert any("cancelled" in m for _, m in engine_module.LAST_REPORTS)


def test_escape_during_export_renders_nothing(engine_module, monkeypatch):
    scene = simple_scene()
    monkeypatch.setattr(engine_module.PlanelightRenderEngine, "cancel_requested",
                        lambda self: True)
    bpy.ops.render.render()
    assert engine_module.LAST_REPORTS == [("INFO", "Planelight: render cancelled during export")]


@pytest.mark.timeout(300)
def test_time_limit_stops_the_render(pl, engine_module, monkeypatch):
    """1/8 fake second a job (of PASSES_PER_JOB passes) and a 1 s limit: the
    limit is seen at the check after the 9th job (the clock counted 8); only
    the 2 x workers - 1 other jobs in flight end after it."""
    scene = simple_scene(48, 36)
    assert _core(pl, "renderer").pass_group(48 * 36, "PATH") == PASSES_PER_JOB
    clock = FakeClock(monkeypatch, pl, step=0.125)
    scene.planelight.method = "PATH"        # PATH's jobs (BIDIR's pilot runs one pass a job)
    scene.planelight.time_limit = 1.0
    scene.planelight.samples = 100000
    bpy.ops.render.render()
    workers = scene.planelight.to_render_settings().worker_count()
    st = engine_module.LAST_STATS
    assert st["cancelled"] is False
    assert 9 <= clock.batches <= 9 + 2 * workers - 1, clock.batches
    assert st["passes"] == clock.batches * PASSES_PER_JOB, (st["passes"], clock.batches)
    assert st["wall_seconds"] == 0.125 * clock.batches          # on the fake clock


# ---------------------------------------------------------------------------
# bad input through the whole engine: a clear report, no crash, no NaN

def test_no_camera_reports_error(engine_module):
    # Blender refuses before the engine runs; the exporter's own SceneError for
    # a missing camera is tested in test_bl_export.py.
    scene = S.fresh()
    S.add_cube(scene)
    scene.render.engine = "PLANELIGHT"
    with pytest.raises(RuntimeError, match="no camera"):
        bpy.ops.render.render()


def test_unsupported_camera_reports_error_without_crash(engine_module):
    scene = simple_scene(16, 12)
    scene.camera.data.type = "PANO"
    # an {'ERROR'} report makes the operator raise in bpy; Blender stays usable
    with pytest.raises(RuntimeError, match="panoramic; Planelight renders perspective"):
        bpy.ops.render.render()
    errors = [m for lvl, m in engine_module.LAST_REPORTS if lvl == "ERROR"]
    assert errors and "perspective" in errors[0]
    scene.camera.data.type = "PERSP"
    S.assert_clean_render(S.render_planelight(scene, samples=1))


def test_empty_scene_renders_the_background(engine_module):
    scene = S.fresh(16, 12)
    S.add_camera(scene, (0, 0, 0), (1, 0, 0))
    S.world_color(scene, (0.25, 0.5, 0.75), strength=2.0)
    img = S.render_planelight(scene, samples=2)
    assert np.allclose(img, (0.5, 1.0, 1.5), atol=1e-5)
    assert ("WARNING", "Planelight: scene has no geometry: only the background is rendered") \
        in engine_module.LAST_REPORTS


@pytest.mark.parametrize("breakage", ["world_without_nodes", "missing_image", "nan_vertices",
                                      "degenerate", "no_world"])
def test_bad_input_renders_finite(engine_module, breakage, tmp_path):
    scene = simple_scene(24, 18)
    if breakage == "world_without_nodes":
        scene.world.node_tree.nodes.clear()
        scene.world.color = (0.2, 0.3, 0.4)
        want = "has no nodes"
    elif breakage == "missing_image":
        img = bpy.data.images.new("ghost", 8, 4, float_buffer=True)
        img.source = "FILE"
        img.filepath = str(tmp_path / "gone.hdr")
        S.world_image(scene, img)
        want = "gone.hdr"
    elif breakage == "nan_vertices":
        nan = float("nan")
        S._mesh_object(scene, "Bad", [(0, 0, 0), (1, 0, 0), (nan, 1, 0), (0, 0, 1)],
                       [(0, 1, 2), (0, 1, 3)])
        want = "NaN"
    elif breakage == "degenerate":
        S._mesh_object(scene, "Flat", [(0, 0, 1), (1, 0, 1), (2, 0, 1), (0, 1, 1)],
                       [(0, 1, 2), (0, 1, 3)])
        want = "degenerate"
    else:
        scene.world = None
        want = "no world"
    img = S.render_planelight(scene, samples=2)
    S.assert_clean_render(img)
    warnings = [m for lvl, m in engine_module.LAST_REPORTS if lvl == "WARNING"]
    assert any(want in m for m in warnings), warnings
    assert not [m for lvl, m in engine_module.LAST_REPORTS if lvl == "ERROR"]


def test_nan_estimates_reach_the_user(pl, engine_module, monkeypatch):
    """NaN camera estimates through Blender: the image stays finite, but the user
    gets a WARNING naming the count, and the count is in the stats and in the
    render metadata.  NaN comes from one render's own environment instance,
    through the core's ``prepare`` hook (the renderer entry is wrapped for this
    test only)."""
    import OpenEXR
    from probes import nan_camera_paths
    renderer = _core(pl, "renderer")
    real = renderer.render

    def core_render(*a, **k):
        return real(*a, prepare=nan_camera_paths(z_min=0.9), **k)
    monkeypatch.setattr(renderer, "render", core_render)
    scene = simple_scene(24, 18)
    img = S.render_planelight(scene, samples=2)
    st = engine_module.LAST_STATS
    n = st["nonfinite_samples"]
    assert np.isfinite(img).all() and 0 < n < 24 * 18 * 2
    warn = [m for lvl, m in engine_module.LAST_REPORTS if lvl == "WARNING"]
    assert any(f"{n} of {24 * 18 * 2} camera samples" in m for m in warn), warn
    with pytest.raises(AssertionError):
        S.assert_clean_render(img)
    _, path = S._read_render_result(scene)
    header = OpenEXR.File(path).header()
    assert header.get("planelight.nonfinite_samples") == str(n), sorted(header)

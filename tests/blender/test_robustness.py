"""Robustness through Blender (issue 5): Esc at any point, 20 renders in a row
without growing memory or leaking Embree scenes, a 2-million-triangle scene,
and bad input (environment texels, black world, camera inside an object,
zero-scale objects, huge scene bounds).

Every case must end with a clear report (``LAST_REPORTS``, which holds what
the engine passed to ``RenderEngine.report``; the bpy module also prints each
report, so the tests check that output too) and a finite image, never a
crash.  Timings and memory are printed (``pytest -s``), not asserted on
wall-clock time; lines starting with ``[robustness]`` are the measurements.
See also tests/test_robustness_core.py.
"""
import gc
import time
import weakref

import numpy as np
import pytest

import bpy

import bl_scene as S
from probes import STAGES, check_stage, count_work_after_flag, reset_counters, snapshot
from stats import assert_clean



def _core(pl, name):
    """The extension's core module ``name``, imported if no render has yet
    (the renderer is imported lazily): order-independent."""
    import importlib
    return importlib.import_module(f"{pl.__name__}.engine.core.{name}")

def say(msg):
    print(f"[robustness] {msg}", flush=True)


def status_mib(key):
    """A field of /proc/self/status (VmRSS, VmHWM) in MiB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    raise KeyError(key)


def reset_peak_rss():
    """Reset VmHWM to the current RSS (Linux: write 5 to clear_refs)."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")


@pytest.fixture
def pl(planelight_addon):
    return planelight_addon


@pytest.fixture
def eng(pl):
    return pl.engine.render_engine


@pytest.fixture
def core(pl):
    """The extension's core modules (the renderer is imported lazily by a render)."""
    import importlib
    import types
    mods = {name: importlib.import_module(f"planelight.engine.core.{name}")
            for name in ("renderer", "accel", "settings")}
    mods["export"] = importlib.import_module("planelight.engine.export")
    return types.SimpleNamespace(**mods)


def warnings_of(eng):
    return [m for lvl, m in eng.LAST_REPORTS if lvl == "WARNING"]


def errors_of(eng):
    return [m for lvl, m in eng.LAST_REPORTS if lvl == "ERROR"]


def base_scene(width=48, height=36, ground=4.0, env="image"):
    scene = S.fresh(width, height)
    S.add_camera(scene, (0, -6, 2), (0, 0, 0.6))
    if env == "image":
        img, _ = S.synthetic_env_image()
        S.world_image(scene, img)
    else:
        S.world_color(scene, (0.6, 0.6, 0.6))
    S.assign(S.add_plane(scene, size=ground), S.material("Ground", "DIFFUSE", (0.5, 0.5, 0.5)))
    S.assign(S.add_uv_sphere(scene, "Ball", (0, 0, 0.8), 0.8),
             S.material("Red", "DIFFUSE", (0.8, 0.2, 0.2)))
    return scene


# ---------------------------------------------------------------------------
# 1. Esc during export, during the first pass and in later passes

class EscProbe:
    """Stands in for ``PlanelightRenderEngine.cancel_requested`` (Esc): it
    starts returning True at a chosen moment, and counts the work that is
    done after that moment.

    flip: ('export', k) at the k-th poll of the exporter; ('stage', name) at
    the first poll of the core in that stage (``probes.STAGES``: setup,
    first_bounce, mid_first_pass); ('passes', k) at the first poll after k
    complete passes.
    """

    def __init__(self, flip):
        self.flip = flip
        self.phase = "export"
        self.polls = {"export": 0, "core": 0}
        self.polls_after = 0
        self.passes = 0
        self.t_core_return = None
        self.core_started = False
        reset_counters(self)

    @property
    def flipped(self):
        return self.t_flip is not None

    def poll(self):
        with self.lock:
            self.polls[self.phase] += 1
            if self.flipped:
                self.polls_after += 1
                return True
            kind, k = self.flip
            if ((kind == "export" and self.phase == "export" and self.polls["export"] >= k) or
                    (kind == "stage" and self.phase == "core" and STAGES[k](self)) or
                    (kind == "passes" and self.phase == "core" and self.passes >= k)):
                self.t_flip = time.perf_counter()
                self.at_flip = snapshot(self)
                return True
            return False

    def install(self, monkeypatch, pl):
        eng, renderer, accel = (pl.engine.render_engine, _core(pl, "renderer"), _core(pl, "accel"))
        probe = self
        monkeypatch.setattr(eng.PlanelightRenderEngine, "cancel_requested",
                            lambda self_: probe.poll())
        real_render = renderer.render

        def core_render(*a, **k):
            probe.phase, probe.core_started = "core", True
            user_update = k.get("update")

            def update(image):
                probe.passes += 1
                if user_update is not None:
                    user_update(image)
            k["update"] = update
            try:
                return real_render(*a, **k)
            finally:
                probe.t_core_return = time.perf_counter()

        monkeypatch.setattr(renderer, "render", core_render)
        count_work_after_flag(monkeypatch, probe, renderer, accel)


ESC_AT = {"export": ("export", 10), "setup": ("stage", "setup"),
          "first_bounce": ("stage", "first_bounce"),
          "mid_first_pass": ("stage", "mid_first_pass"), "later_pass": ("passes", 2)}
# 640 x 450 = 288,000 pixels: three batches a pass at the production batch size
# (renderer.BATCH_PIXELS 131,072, split evenly: 96,000 each; checked in the
# test), so with two workers a third batch of pass 0 is still to run when the
# first poll after one has finished comes ("mid_first_pass")
ESC_W, ESC_H, PER_PASS = 640, 450, 3


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
@pytest.mark.parametrize("when", list(ESC_AT))
def test_escape_at_any_point(pl, core, eng, monkeypatch, capfd, method, when):
    npix = ESC_W * ESC_H
    assert -(-npix // core.renderer.batch_size(npix)) == PER_PASS
    scene = base_scene(ESC_W, ESC_H)
    for i in range(30):                                   # enough objects for 10 export polls
        S.add_cube(scene, f"Crate{i}", location=(-3 + 0.2 * i, 2.5, 0.1), size=0.08)
    probe = EscProbe(ESC_AT[when])
    probe.install(monkeypatch, pl)
    pls = scene.planelight
    pls.method, pls.samples, pls.seed, pls.time_limit = method, 100000, 1, 0.0
    t0 = time.perf_counter()
    bpy.ops.render.render()
    t_op = time.perf_counter()
    assert probe.flipped
    assert not errors_of(eng), eng.LAST_REPORTS
    out = capfd.readouterr().out
    if when == "export":
        # the exporter stops at the poll that saw Esc; the core never starts
        assert not probe.core_started and probe.polls_after == 0
        assert eng.LAST_REPORTS == [("INFO", "Planelight: render cancelled during export")]
        assert "Planelight: render cancelled during export" in out
        say(f"Esc {method} during export (poll {probe.polls['export']}): "
            f"{1e3 * (t_op - probe.t_flip):.1f} ms to the operator's return")
        return
    workers = pls.to_render_settings().worker_count()
    st = eng.LAST_STATS
    assert st["cancelled"] is True
    # Esc came where the case's name says (the counters at the flipping poll)
    if when == "later_pass":
        assert probe.at_flip["passes"] == 2 and probe.at_flip["batches_done"] >= 2 * PER_PASS
    else:
        check_stage(when, probe.at_flip, PER_PASS)
    if when == "setup":
        assert probe.batches_started == 0
    # after Esc: each running worker may finish the bounce it is in (one
    # Embree query started), and at most the 2 x workers batches in flight end
    assert probe.queries_after <= workers, probe.queries_after
    assert probe.batches_after <= 2 * workers, probe.batches_after
    if when == "later_pass":
        assert st["passes"] == 2 and probe.queries > 0
    else:
        assert st["passes"] == 0
    assert any(m.startswith("Planelight: cancelled after") for _, m in eng.LAST_REPORTS)
    assert "Planelight: cancelled after" in out
    img, _ = S._read_render_result(scene)
    assert img.shape == (ESC_H, ESC_W, 3)
    S.assert_clean_render(img)
    if when == "later_pass":
        assert img.mean() > 0.05                            # the partial image is kept
    say(f"Esc {method} {when}: core returned {1e3 * (probe.t_core_return - probe.t_flip):.1f} ms "
        f"after the flag, operator {1e3 * (t_op - probe.t_flip):.1f} ms; Embree queries started "
        f"after {probe.queries_after}, batches ended after {probe.batches_after}, passes "
        f"{st['passes']}, render {t_op - t0:.2f} s, at the flag {probe.at_flip}")


def test_escape_while_a_big_mesh_is_converted(pl, core, eng, monkeypatch):
    """Esc pressed while the exporter reads a mesh: the triangle cleaning (the
    costliest stage, ~55% of the export of a 2M-triangle grid) should not run."""
    export = pl.engine.export
    scene = base_scene(16, 12)
    pressed = {"esc": False, "cleaned_after": 0}
    real_read, real_clean = export._read_mesh, export._clean_triangles

    def read_mesh(obj, *a, **k):
        out = real_read(obj, *a, **k)
        pressed["esc"] = True                     # Esc arrives during the conversion
        return out

    def clean(*a, **k):
        if pressed["esc"]:
            pressed["cleaned_after"] += 1
        return real_clean(*a, **k)
    monkeypatch.setattr(export, "_read_mesh", read_mesh)
    monkeypatch.setattr(export, "_clean_triangles", clean)
    monkeypatch.setattr(eng.PlanelightRenderEngine, "cancel_requested",
                        lambda self_: pressed["esc"])
    bpy.ops.render.render()
    assert eng.LAST_REPORTS == [("INFO", "Planelight: render cancelled during export")]
    assert pressed["cleaned_after"] == 0, pressed


# ---------------------------------------------------------------------------
# 2. twenty renders in a row: memory and Embree scenes

GRID_CUTS = 160                      # a 161 x 161 grid: 51200 triangles


def leak_scene():
    scene = S.fresh(16, 12)
    S.add_camera(scene, (0, -6, 3), (0, 0, 0))
    S.world_color(scene, (0.6, 0.6, 0.6))
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=GRID_CUTS, y_subdivisions=GRID_CUTS, size=8)
    S.assign(S.add_uv_sphere(scene, "Ball", (0, 0, 0.8), 0.8, 16, 8),
             S.material("Red", "DIFFUSE", (0.8, 0.2, 0.2)))
    pls = scene.planelight
    pls.samples, pls.time_limit = 1, 0.0
    return scene


def per_render_footprint(num_tris, num_verts):
    """A lower estimate of what one render's RenderContext holds (bytes):
    the Accel's float64 p0, e1, e2, ng (96 B/triangle) and corner normals
    (72 B/triangle), three int64 per-triangle arrays (24 B), and Embree's own
    float32 vertex and int32 index copies; the BVH itself is not counted."""
    return num_tris * (96 + 72 + 24 + 12) + num_verts * 12


def embree_scenes_alive():
    return sum(1 for o in gc.get_objects() if type(o).__name__ == "EmbreeScene")


def test_twenty_renders_no_memory_growth_no_embree_leak(pl, core, eng, monkeypatch):
    renderer = _core(pl, "renderer")
    refs = []                                # weakrefs to each render's context and Accel

    class Watched(renderer.RenderContext):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            refs.append((weakref.ref(self), weakref.ref(self.accel)))
    monkeypatch.setattr(renderer, "RenderContext", Watched)

    scene = leak_scene()
    gc.collect()
    scenes_before = embree_scenes_alive()
    rss = {}
    t0 = time.perf_counter()
    for i in range(1, 21):
        scene.planelight.method = "PATH" if i % 2 else "LIGHT"
        scene.planelight.seed = i
        bpy.ops.render.render()
        assert not errors_of(eng), eng.LAST_REPORTS
        if i in (5, 20):
            gc.collect()
            rss[i] = status_mib("VmRSS")
    took = time.perf_counter() - t0
    gc.collect()
    tris = sum(len(o.data.polygons) * 2 for o in scene.objects if o.type == "MESH")
    verts = sum(len(o.data.vertices) for o in scene.objects if o.type == "MESH")
    footprint = per_render_footprint(tris, verts) / 2 ** 20
    growth = rss[20] - rss[5]
    img, _ = S._read_render_result(scene)
    S.assert_clean_render(img)
    assert img.mean() > 0.05
    # every render's context, Accel and Embree scene are gone
    assert len(refs) == 20
    assert all(c() is None and a() is None for c, a in refs)
    assert embree_scenes_alive() == scenes_before
    # 15 renders may not add up to more than two renders' worth of scene:
    # keeping one Embree scene per render would add 15 x the footprint
    assert growth < 2 * footprint, (rss, footprint)
    say(f"20 renders ({tris} triangles, 16x12, 1 spp, PATH/LIGHT alternating) in {took:.1f} s: "
        f"VmRSS {rss[5]:.1f} MiB after 5, {rss[20]:.1f} MiB after 20 (growth {growth:+.1f} MiB; "
        f"bound {2 * footprint:.1f} MiB = 2 x the estimated per-render footprint "
        f"{footprint:.1f} MiB); EmbreeScene objects alive {embree_scenes_alive()}")


def test_memory_check_catches_a_leaked_context(pl, core, eng, monkeypatch):
    """The check above is meaningful: keep each render's context alive (as a
    leak would) and five renders already grow more than the bound for 15."""
    renderer = _core(pl, "renderer")
    kept = []

    class Leaky(renderer.RenderContext):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            kept.append(self)
    monkeypatch.setattr(renderer, "RenderContext", Leaky)
    scene = leak_scene()
    bpy.ops.render.render()
    gc.collect()
    before, scenes_before = status_mib("VmRSS"), embree_scenes_alive()
    for i in range(5):
        bpy.ops.render.render()
    gc.collect()
    growth = status_mib("VmRSS") - before
    tris = sum(len(o.data.polygons) * 2 for o in scene.objects if o.type == "MESH")
    verts = sum(len(o.data.vertices) for o in scene.objects if o.type == "MESH")
    footprint = per_render_footprint(tris, verts) / 2 ** 20
    leaked_scenes = embree_scenes_alive() - scenes_before
    kept.clear()
    gc.collect()
    assert leaked_scenes == 5
    assert growth > 2 * footprint, (growth, footprint)
    say(f"deliberate leak (context kept per render): {growth:+.1f} MiB over 5 renders = "
        f"{growth / 5:.1f} MiB per render (estimated footprint {footprint:.1f} MiB), "
        f"{leaked_scenes} EmbreeScene objects leaked")


# ---------------------------------------------------------------------------
# 3. two million triangles (and 2M degenerate ones) with bounded memory

BYTES_PER_TRIANGLE_BOUND = 1024


def test_two_million_triangles_bounded_memory(pl, core, eng):
    """A 1000 x 1000-cut grid (2,000,000 triangles): export, render LIGHT at
    32x24 with 1 sample.  Peak RSS above the level before the export must
    stay below 1 KiB per triangle: SceneData (~70 B/tri) plus the Accel's
    float64 working set (~500 B/tri at its peak) plus Embree's BVH
    (~100 B/tri) need about 700 B/tri."""
    export = pl.engine.export
    renderer, settings_mod = _core(pl, "renderer"), _core(pl, "settings")
    scene = S.fresh(32, 24)
    S.add_camera(scene, (0, -6, 3), (0, 0, 0))
    S.world_color(scene, (0.6, 0.6, 0.6))
    t = time.perf_counter()
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=1000, y_subdivisions=1000, size=8)
    grid = bpy.context.active_object
    t_build = time.perf_counter() - t
    gc.collect()
    reset_peak_rss()
    base = status_mib("VmRSS")

    polls = []

    def export_cancel():
        polls.append(time.perf_counter())
        return False
    t = time.perf_counter()
    data = export.export_scene(bpy.context.evaluated_depsgraph_get(), scene, cancel=export_cancel)
    t_end = time.perf_counter()
    t_export = t_end - t
    no_poll_export = float(np.max(np.diff([t] + polls + [t_end])))
    hwm_export = status_mib("VmHWM")
    T = data.num_triangles
    assert T == 2_000_000

    core_polls = []

    def cancel():
        core_polls.append(time.perf_counter())
        return False
    t = time.perf_counter()
    out = renderer.render(data, settings_mod.RenderSettings(method="LIGHT", samples=1, seed=1),
                          cancel=cancel)
    t_render = time.perf_counter() - t
    hwm = status_mib("VmHWM")
    assert_clean(out)
    assert out.image.mean() > 0.05 and out.passes == 1
    bound = base + BYTES_PER_TRIANGLE_BOUND * T / 2 ** 20
    assert hwm < bound, (base, hwm_export, hwm, bound)
    # the longest stretch in which Esc would not be noticed (see the report)
    no_poll_core = core_polls[0] - t
    say(f"2M triangles: grid built in {t_build:.2f} s; export {t_export:.2f} s "
        f"(longest stretch without an Esc poll {no_poll_export:.2f} s); LIGHT 32x24 1 spp "
        f"{t_render:.2f} s (setup {out.stats['setup_seconds']:.2f} s, first Esc poll after "
        f"{no_poll_core:.2f} s); VmRSS before export {base:.0f} MiB, peak {hwm_export:.0f} MiB "
        f"after export, {hwm:.0f} MiB after render (+{(hwm - base) * 2 ** 20 / T:.0f} B/triangle;"
        f" bound {bound:.0f} MiB = +{BYTES_PER_TRIANGLE_BOUND} B/triangle)")
    del data, out
    gc.collect()

    # the same grid flattened onto a line: 2M degenerate triangles next to a cube
    grid.scale = (1.0, 0.0, 1.0)
    S.assign(S.add_cube(scene, "Box", (0, 0, 0.5), 0.5), S.material("Red", "DIFFUSE", (0.8, 0.2, 0.2)))
    scene.planelight.samples, scene.planelight.method = 1, "LIGHT"
    t = time.perf_counter()
    bpy.ops.render.render()
    t_degenerate = time.perf_counter() - t
    assert "Planelight: Dropped 2000000 degenerate (zero-area) triangle(s)" in warnings_of(eng), \
        eng.LAST_REPORTS
    assert not errors_of(eng)
    img, _ = S._read_render_result(scene)
    S.assert_clean_render(img)
    assert img.mean() > 0.05
    say(f"2M degenerate triangles (grid scaled to zero in Y) + a cube, bpy render LIGHT 1 spp: "
        f"{t_degenerate:.2f} s, reports {eng.LAST_REPORTS}")


# ---------------------------------------------------------------------------
# 5. bad input

def bad_texel_image():
    img = bpy.data.images.new("bad_texels", 64, 32, alpha=True, float_buffer=True)
    img.colorspace_settings.name = "Linear Rec.709"
    px = np.full((32, 64, 4), 0.5, np.float32)
    px[3, 5, 0] = np.nan
    px[4, 6, 1] = np.inf
    px[5, 7, 2] = -np.inf
    px[20:22, 10:14, :3] = -3.0
    img.pixels.foreach_set(px.reshape(-1))
    img.pack()
    return img


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_nan_inf_negative_texels_render_finite(eng, method):
    scene = base_scene(24, 18)
    S.world_image(scene, bad_texel_image())
    img = S.render_planelight(scene, samples=2, method=method)
    S.assert_clean_render(img)
    assert img.min() >= 0 and img.mean() > 0.05
    assert not errors_of(eng), eng.LAST_REPORTS


def test_nan_inf_negative_texels_are_reported(eng):
    scene = base_scene(24, 18)
    S.world_image(scene, bad_texel_image())
    S.render_planelight(scene, samples=1)
    text = " | ".join(warnings_of(eng))
    assert "NaN" in text and "negative" in text, eng.LAST_REPORTS


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_black_world_warns_and_renders_black(eng, capfd, method):
    scene = base_scene(24, 18)
    S.world_color(scene, (0.0, 0.0, 0.0))
    img = S.render_planelight(scene, samples=2, method=method)
    S.assert_clean_render(img)
    assert img.max() == 0.0
    msg = "Planelight: The environment is black: the image will be black."
    assert msg in warnings_of(eng), eng.LAST_REPORTS
    assert msg in capfd.readouterr().out                  # it reached Blender's report


def camera_in_cube_scene():
    scene = base_scene(24, 18)
    cam = scene.camera
    S.assign(S.add_cube(scene, "Shell", tuple(cam.location), 0.5),
             S.material("Shell", "DIFFUSE", (0.8, 0.8, 0.8)))
    return scene


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_camera_inside_object_renders_finite(eng, method):
    img = S.render_planelight(camera_in_cube_scene(), samples=2, method=method)
    S.assert_clean_render(img)
    assert img.max() == 0.0       # closed: no light gets in
    assert not errors_of(eng), eng.LAST_REPORTS


def test_camera_inside_object_is_reported(eng):
    S.render_planelight(camera_in_cube_scene(), samples=1)
    assert any("inside" in m for m in warnings_of(eng)), eng.LAST_REPORTS


@pytest.mark.parametrize("how", ["all_axes", "one_axis", "only_object"])
def test_zero_scale_objects(eng, capfd, how):
    scene = base_scene(24, 18)
    ball = scene.objects["Ball"]
    if how == "all_axes":
        ball.scale = (0.0, 0.0, 0.0)
        ball.data.calc_loop_triangles()
        n = len(ball.data.loop_triangles)
        want = f"Planelight: Dropped {n} degenerate (zero-area) triangle(s)"
    elif how == "one_axis":
        # a cube flattened to its top and bottom squares: its 8 side triangles
        # have no area (the flat sphere-disc ball stays: it is valid geometry)
        S.add_cube(scene, "Flat", (1.5, 0.0, 0.5), 0.4).scale = (1.0, 1.0, 0.0)
        ball.scale = (1.0, 0.0, 1.0)
        want = "Planelight: Dropped 8 degenerate (zero-area) triangle(s)"
    else:
        scene.objects["Ground"].scale = (0.0, 0.0, 0.0)
        ball.scale = (0.0, 0.0, 0.0)
        want = "Planelight: scene has no geometry: only the background is rendered"
    for method in ("PATH", "LIGHT"):
        img = S.render_planelight(scene, samples=2, method=method)
        S.assert_clean_render(img)
        assert img.mean() > 0.05
        assert any(want in m for m in warnings_of(eng)), eng.LAST_REPORTS
        assert not errors_of(eng), eng.LAST_REPORTS
    assert want in capfd.readouterr().out


def test_huge_ground_plane_light_is_finite(eng):
    """A 1e6 x 1e6 ground and a small ball in view: finite images.  (This
    camera sees the ground up to the horizon, so enough light paths reach it;
    the warning for wasted light paths is tested in test_robustness_core.py.)"""
    scene = base_scene(24, 18, ground=5e5, env="color")
    for method in ("LIGHT", "PATH"):
        img = S.render_planelight(scene, samples=16, method=method)
        S.assert_clean_render(img)
        assert img.min() >= 0
        assert not errors_of(eng), eng.LAST_REPORTS
        st = eng.LAST_STATS
        say(f"1e6-wide ground, bpy {method} 24x18 16 spp: image mean {img.mean():.3f}, "
            f"photons reaching the camera {st.get('photon_camera_share', float('nan')):.2e}, "
            f"reports {eng.LAST_REPORTS}")

"""Sun lamps against Cycles (issue 12): a ground plane with a small floating
occluder, lit by a Sun lamp alone (angle 0 and 10 degrees) and by a sun plus
an HDRI, rendered by PATH, LIGHT and BIDIR and compared per region with Cycles
(|a - b| < 4 combined se, ``bl_scene.agreement``).

Each case has a deliberately wrong Planelight variant that must fail the
same check.  The variants live in one render's own instances: the scene is
exported by ``export_scene`` (the exporter the engine uses) and rendered by
the core ``render(prepare=...)``, which edits that render's ``Sun`` /
``LightSet`` / ``LightTracer`` objects only:
- strength read as radiance (the cone's radiance = E instead of E / (pi sin^2 a));
- the cone ignored (a 10-degree sun rendered as a delta direction: hard
  shadow instead of the penumbra);
- the light split's probability left out of the pdf (LIGHT: the photon split
  between world and sun; PATH: the NEE light choice; BIDIR: both, in the
  flux and in the MIS quantities).
"""
import math

import numpy as np
import pytest

import bpy

import bl_scene as S
from scenekit import primitives as P

Z_MAX = 4.0
K = 4
K_WRONG = 2
SPP = 32
GRID = (6, 8)
SUN_DIR = (0.35, -0.25, 1.0)
SUN_E = 3.0
SUN_COLOR = (1.0, 0.9, 0.75)


def _sun_scene(angle_deg, hdri=False):
    scene = S.fresh(32, 24)
    # looking down at the occluder's shadow (centre -1.1 (x, y) / z of SUN_DIR)
    S.add_camera(scene, (-0.385, -0.025, 3.0), (-0.385, 0.275, 0.0), lens=90)
    if hdri:
        img, _ = S.synthetic_env_image()
        S.world_image(scene, img, strength=0.5)
    else:
        S.world_color(scene, (0.0, 0.0, 0.0), 0.0)
    # a ground just larger than the view, so that LIGHT's photons land in it
    P.plane(scene, "Ground", half=0.8, center=(-0.385, 0.275),
            material=S.material("Ground", "DIFFUSE", (0.6, 0.6, 0.6)))
    occ = P.plane(scene, "Occluder", half=0.12, z=1.1,
                  material=S.material("Occ", "DIFFUSE", (0.3, 0.5, 0.2)))
    assert occ is not None
    P.sun(scene, SUN_DIR, SUN_E, SUN_COLOR, angle_deg)
    return scene


CASES = {"sun0": (0.0, False), "sun10": (10.0, False), "sun_hdri": (10.0, True),
         "sun0_hdri": (0.0, True)}


@pytest.fixture(scope="module")
def cycles_sun(planelight_addon):
    out = {}
    for name, (angle, hdri) in CASES.items():
        scene = _sun_scene(angle, hdri)
        out[name] = [S.render_cycles(scene, samples=4 * SPP, seed=k) for k in range(K)]
    return out


def _ours(name, method):
    scene = _sun_scene(*CASES[name])
    imgs = [S.render_planelight(scene, samples=SPP, seed=k, method=method) for k in range(K)]
    S.assert_clean_render(imgs[-1])
    return imgs


def _ours_core(name, method, prepare, k=K):
    """The same scene through the exporter and the core, one render's
    instances changed by ``prepare(ctx, tracer)``; ``k`` seeds."""
    from planelight.engine.export import export_scene
    from planelight.engine.core.renderer import render
    from planelight.engine.core.settings import RenderSettings
    scene = _sun_scene(*CASES[name])
    data = export_scene(bpy.context.evaluated_depsgraph_get(), scene)
    return [render(data, RenderSettings(method=method, samples=SPP, seed=seed, max_bounces=8),
                   prepare=prepare).image for seed in range(k)]


def _z(ours, cycles):
    z, ma, mb, se = S.agreement(ours, cycles, *GRID)
    return z


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR"])
@pytest.mark.parametrize("name", list(CASES))
def test_sun_matches_cycles(cycles_sun, name, method):
    ours = _ours(name, method)
    z, ma, mb, se = S.agreement(ours, cycles_sun[name], *GRID)
    w = np.unravel_index(np.argmax(z), z.shape)
    print(f"[sun] {name} {method}: z max {z.max():.2f} (ours {ma[w]:.4g} cycles {mb[w]:.4g})")
    assert z.max() < Z_MAX, (f"{name} {method}: region {w[:2]} ours {ma[w]:.5g} cycles "
                             f"{mb[w]:.5g} se {se[w]:.3g} z {z.max():.1f}")


def test_the_export_of_a_sun(planelight_addon):
    from planelight.engine.export import export_scene
    scene = _sun_scene(10.0)
    d = export_scene(bpy.context.evaluated_depsgraph_get(), scene)
    assert len(d.suns) == 1 and not any("lamp" in w for w in d.warnings), d.warnings
    s = d.suns[0]
    want = np.array(SUN_DIR) / np.linalg.norm(SUN_DIR)
    assert np.allclose(s.direction / np.linalg.norm(s.direction), want, atol=1e-6)
    assert s.strength == pytest.approx(SUN_E) and s.angle == pytest.approx(math.radians(10))


# -- the wrong variants ---------------------------------------------------------

def _strength_as_radiance(ctx, tracer):
    for s in ctx.suns:
        s.radiance = s.irradiance.copy()


def _cone_ignored(ctx, tracer):
    for s in ctx.suns:
        s.delta = True


def _split_left_out(ctx, tracer):
    if tracer is not None:                    # LIGHT: the photon split
        tracer.split_in_pdf = False
    ctx.lights.select_in_pdf = False          # PATH (and LIGHT's camera half): NEE choice


WRONG = [("sun10", "PATH", _strength_as_radiance), ("sun10", "LIGHT", _strength_as_radiance),
         ("sun10", "PATH", _cone_ignored), ("sun10", "LIGHT", _cone_ignored),
         ("sun_hdri", "PATH", _split_left_out), ("sun_hdri", "LIGHT", _split_left_out),
         ("sun10", "BIDIR", _strength_as_radiance),
         ("sun10", "BIDIR", _cone_ignored), ("sun_hdri", "BIDIR", _split_left_out)]


@pytest.mark.parametrize("name,method,wrong", WRONG, ids=[f"{n}-{m}-{w.__name__[1:]}"
                                                          for n, m, w in WRONG])
def test_sun_check_catches_wrong_variant(cycles_sun, name, method, wrong):
    """K_WRONG seeds: the se is pooled over pixels (bl_scene.mean_and_se), and
    every variant misses by z > 19 at K = 4 (z scales as sqrt(K))."""
    z = _z(_ours_core(name, method, wrong, k=K_WRONG), cycles_sun[name])
    print(f"[sun] wrong {wrong.__name__} {name} {method}: z max {z.max():.1f}")
    assert z.max() > Z_MAX, f"{wrong.__name__} not detected on {name} {method} (z {z.max():.1f})"


def test_core_render_of_the_export_agrees(cycles_sun):
    """The export + core path used by the wrong variants is itself right."""
    z = _z(_ours_core("sun_hdri", "LIGHT", None), cycles_sun["sun_hdri"])
    assert z.max() < Z_MAX, z.max()


class _Layout:
    def __init__(self, log):
        self.log = log
        self.use_property_split = self.use_property_decorate = False

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties, name
        self.log.append(name)

    def label(self, text="", **kw):
        self.log.append(text)

    def column(self, **kw):
        return self

    row = column


def test_light_panel_shows_what_planelight_reads(planelight_addon):
    pl = planelight_addon
    panel = pl.ui.panels.PLANELIGHT_DATA_PT_light
    assert panel.is_registered
    for kind, want in (("SUN", {"type", "color", "energy", "angle"}), ("POINT", {"type"})):
        log = []
        ctx = type("C", (), {"light": bpy.data.lights.new(kind, kind), "scene": bpy.context.scene})()
        panel.draw(type("P", (), {"layout": _Layout(log)})(), ctx)
        assert want <= set(log), log
        assert (kind == "SUN") == (not any("ignored" in s for s in log)), log

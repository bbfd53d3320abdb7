"""``scene.planelight``: the user settings of DESIGN.md sec. 9.

The defaults come from ``engine.core.settings.RenderSettings`` so the UI and the
core can never disagree.  Enum items carry explicit indices: Blender stores
the index in .blend files, so reordering or inserting items later must keep
these numbers (append new items with new numbers).
"""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty

from ..engine.core.settings import RenderSettings

_DEFAULTS = RenderSettings()

METHOD_ITEMS = [
    ("PATH", "Path Tracing",
     "Camera path tracer: next event estimation to the environment, BSDF "
     "sampling, multiple importance sampling", 0),
    ("LIGHT", "Light Tracing",
     "Light tracer whose paths start on the environment by plane sampling; "
     "camera rays cover what a light tracer cannot reach", 1),
    ("BIDIR", "Bidirectional",
     "Camera paths and plane-sampled light paths, every connection strategy "
     "combined by multiple importance sampling", 2),
    ("VCM", "Connection and Merging",
     "Bidirectional plus photon merging (vertex connection and merging): for caustics "
     "seen through glass or in mirrors, which no connection reaches", 3),
]

MIS_HEURISTIC_ITEMS = [
    ("POWER", "Power", "Power heuristic (exponent 2)", 0),
    ("BALANCE", "Balance", "Balance heuristic", 1),
]

PLANE_DOMAIN_ITEMS = [
    ("DISK", "Disk", "Disk of the scene's bounding sphere radius (pbrt-v4, Mitsuba 3)", 0),
    ("RECT", "Rectangle", "Bounding rectangle of the projected scene box", 1),
    ("HULL", "Box Projection", "Exact projection of the scene's bounding box (a hexagon)", 2),
    ("BOXES", "Object Boxes", "Union of the projections of per-object bounding boxes", 3),
]

DIRECTION_SAMPLING_ITEMS = [
    ("UNIFORM", "Uniform", "Uniform directions over the sphere", 0),
    ("LUMINANCE", "Luminance", "Directions proportional to the environment's luminance", 1),
    ("PRODUCT", "Luminance x Area",
     "Luminance times the area of the plane region, so photons carry nearly equal flux", 2),
]

SAMPLER_ITEMS = [
    ("SOBOL", "Sobol",
     "Owen-scrambled Sobol sequence (randomized quasi-Monte Carlo): samples of a pixel, "
     "and the light paths of a render, are stratified; unbiased", 0),
    ("RANDOM", "Random", "Independent uniform random numbers (for comparison)", 1),
]


def _enum_default(items, name):
    if name not in {i[0] for i in items}:
        raise ValueError(f"default {name!r} is not one of the enum items")
    return name


class PlanelightRenderSettings(bpy.types.PropertyGroup):
    method: EnumProperty(
        name="Method", description="Rendering algorithm",
        items=METHOD_ITEMS, default=_enum_default(METHOD_ITEMS, _DEFAULTS.method))
    samples: IntProperty(
        name="Samples",
        description="Camera samples per pixel; the light tracer emits samples x pixels paths",
        default=_DEFAULTS.samples, min=1, soft_max=4096)
    preview_samples: IntProperty(
        name="Viewport",
        description="Samples per pixel of Rendered viewport shading (it starts at reduced "
                    "resolution and refines up to this many samples at full resolution)",
        default=32, min=1, soft_max=4096)
    time_limit: FloatProperty(
        name="Time Limit",
        description="Stop after this many seconds, or when all samples are done, "
                    "whichever comes first (0 = no limit)",
        default=_DEFAULTS.time_limit, min=0.0, soft_max=3600.0, subtype='TIME_ABSOLUTE',
        unit='TIME_ABSOLUTE')
    seed: IntProperty(
        name="Seed", description="Random seed; the same seed gives the same image",
        default=_DEFAULTS.seed, min=0)
    max_bounces: IntProperty(
        name="Max Bounces", description="Maximum number of bounces of a path",
        default=_DEFAULTS.max_bounces, min=0, soft_max=64)
    plane_domain: EnumProperty(
        name="Plane Region",
        description="Region of the plane perpendicular to a light direction on which "
                    "light paths start",
        items=PLANE_DOMAIN_ITEMS,
        default=_enum_default(PLANE_DOMAIN_ITEMS, _DEFAULTS.plane_domain))
    direction_sampling: EnumProperty(
        name="Directions", description="How light directions are chosen on the environment",
        items=DIRECTION_SAMPLING_ITEMS,
        default=_enum_default(DIRECTION_SAMPLING_ITEMS, _DEFAULTS.direction_sampling))
    threads: IntProperty(
        name="Workers", description="Render worker processes (0 = all cores); threads if processes cannot start",
        default=_DEFAULTS.threads, min=0, soft_max=256)
    sampler: EnumProperty(
        name="Pattern", description="How the random numbers of the samples are drawn",
        items=SAMPLER_ITEMS, default=_enum_default(SAMPLER_ITEMS, _DEFAULTS.sampler))
    vcm_radius: FloatProperty(
        name="Merge Radius",
        description="Initial photon merging radius in scene units; it shrinks with every pass "
                    "(0 = automatic: one pixel footprint at the scene's distance)",
        default=_DEFAULTS.vcm_radius, min=0.0, soft_max=1.0, subtype='DISTANCE', unit='LENGTH')
    vcm_alpha: FloatProperty(
        name="Radius Shrink",
        description="Progressive radius exponent alpha: pass i (from 0) merges within "
                    "r_0 (i + 1)^((alpha - 1) / 2); "
                    "below 1 the estimate converges (1 = fixed radius, biased)",
        default=_DEFAULTS.vcm_alpha, min=0.01, max=1.0)
    # Developer settings (Python API only, not drawn on the panels).
    bidir_heuristic: EnumProperty(
        name="BIDIR MIS Heuristic", description="Developer: weighting of the BIDIR strategies",
        items=MIS_HEURISTIC_ITEMS,
        default=_enum_default(MIS_HEURISTIC_ITEMS, _DEFAULTS.bidir_heuristic))
    bidir_strategy_images: BoolProperty(
        name="BIDIR Strategy Images",
        description="Developer: also keep the weighted contribution of every strategy (s, t) "
                    "of path depths 0-4 as separate images",
        default=_DEFAULTS.bidir_strategy_images)
    bidir_light_auto: BoolProperty(
        name="Automatic Light Paths",
        description="Developer: BIDIR chooses per render, from a pilot of three passes, "
                    "the fraction of its passes that trace light paths (none where the camera "
                    "strategies carry the light)",
        default=_DEFAULTS.bidir_light_fraction < 0)
    bidir_light_fraction: FloatProperty(
        name="Light Path Fraction",
        description="Developer: when not automatic, the fraction of BIDIR's passes that trace "
                    "one light path per pixel (1 = every pass, 0 = none)",
        default=1.0, min=0.0, max=1.0)
    bidir_camera_samples: IntProperty(
        name="Camera Samples Behind Glass",
        description="Developer: BIDIR's camera samples per pass of each pixel that sees a "
                    "mirror or glass first (0 = chosen by the pilot with the light paths)",
        default=_DEFAULTS.bidir_camera_samples, min=0, max=8)

    glass_split: BoolProperty(
        name="Split at Glass",
        description="Developer: camera paths follow both reflection and refraction at glass "
                    "they see directly or through glass (fewer fireflies from a sun seen in "
                    "glass); off: one of them, drawn by its Fresnel probability",
        default=_DEFAULTS.glass_split)

    def to_render_settings(self) -> RenderSettings:
        """The core's plain settings object (no bpy types inside)."""
        return RenderSettings(
            method=self.method, samples=int(self.samples), time_limit=float(self.time_limit),
            seed=int(self.seed), max_bounces=int(self.max_bounces),
            plane_domain=self.plane_domain, direction_sampling=self.direction_sampling,
            threads=int(self.threads), bidir_heuristic=self.bidir_heuristic,
            bidir_strategy_images=bool(self.bidir_strategy_images),
            bidir_light_fraction=(-1.0 if self.bidir_light_auto
                                  else float(self.bidir_light_fraction)),
            bidir_camera_samples=int(self.bidir_camera_samples),
            sampler=self.sampler, vcm_radius=float(self.vcm_radius),
            vcm_alpha=float(self.vcm_alpha), glass_split=bool(self.glass_split))


def register():
    bpy.utils.register_class(PlanelightRenderSettings)
    bpy.types.Scene.planelight = PointerProperty(
        type=PlanelightRenderSettings, name="Planelight", description="Planelight render settings")


def unregister():
    if hasattr(bpy.types.Scene, "planelight"):
        del bpy.types.Scene.planelight
    bpy.utils.unregister_class(PlanelightRenderSettings)

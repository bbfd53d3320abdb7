"""Render Properties panels for Planelight, laid out like Cycles'.

Our own panels share ``PlanelightPanel`` (COMPAT_ENGINES + poll on the
engine).  Blender's standard panels that make sense for any engine (output,
format, frame range, colour management, camera, object, world/material node
surfaces) are shown by adding ``'PLANELIGHT'`` to their COMPAT_ENGINES on
register and removing it again on unregister.
"""
import bpy

ENGINE_ID = "PLANELIGHT"


def split_layout(layout):
    """``layout`` with labels on the left and no animation decorators, as
    Cycles' panels."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


class PlanelightPanel:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    COMPAT_ENGINES = {ENGINE_ID}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES



class PLANELIGHT_RENDER_PT_sampling(PlanelightPanel, bpy.types.Panel):
    bl_label = "Sampling"

    def draw(self, context):
        layout = split_layout(self.layout)
        pl = context.scene.planelight
        layout.prop(pl, "method")
        col = layout.column(align=True)
        col.prop(pl, "samples", text="Render")
        col.prop(pl, "preview_samples")
        col.prop(pl, "time_limit")
        layout.prop(pl, "seed")
        layout.prop(pl, "sampler")


class PLANELIGHT_RENDER_PT_light_paths(PlanelightPanel, bpy.types.Panel):
    bl_label = "Light Paths"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = split_layout(self.layout)
        pl = context.scene.planelight
        layout.prop(pl, "max_bounces")
        col = layout.column(align=True)
        col.active = pl.method == "VCM"                  # photon merging (engine/core/vcm.py)
        col.prop(pl, "vcm_radius")
        col.prop(pl, "vcm_alpha")


class PLANELIGHT_RENDER_PT_environment(PlanelightPanel, bpy.types.Panel):
    bl_label = "Environment"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = split_layout(self.layout)
        pl = context.scene.planelight
        # Plane sampling drives the light paths of LIGHT, BIDIR and VCM.
        layout.active = pl.method in {"LIGHT", "BIDIR", "VCM"}
        col = layout.column()
        col.prop(pl, "plane_domain")
        col.prop(pl, "direction_sampling")


class PLANELIGHT_RENDER_PT_performance(PlanelightPanel, bpy.types.Panel):
    bl_label = "Performance"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = split_layout(self.layout)
        layout.prop(context.scene.planelight, "threads")


class PLANELIGHT_RENDER_PT_developer(PlanelightPanel, bpy.types.Panel):
    """Developer settings, closed by default and apart from the main panel."""
    bl_label = "Developer"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = split_layout(self.layout)
        pl = context.scene.planelight
        layout.prop(pl, "glass_split")
        col = layout.column()
        col.active = pl.method in {"BIDIR", "VCM"}
        col.prop(pl, "bidir_heuristic")
        col.prop(pl, "bidir_strategy_images")
        col.prop(pl, "bidir_light_auto")
        sub = col.column()
        sub.active = pl.method == "BIDIR" and not pl.bidir_light_auto
        sub.prop(pl, "bidir_light_fraction")
        sub = col.column()
        sub.active = pl.method == "BIDIR"
        sub.prop(pl, "bidir_camera_samples")


class PLANELIGHT_DATA_PT_light(bpy.types.Panel):
    """The lamp's settings Planelight reads (Blender's own Light panel shows
    only the type for engines other than Cycles and EEVEE)."""
    bl_label = "Light"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "data"
    COMPAT_ENGINES = {ENGINE_ID}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES and context.light is not None

    def draw(self, context):
        layout = self.layout
        light = context.light
        layout.row().prop(light, "type", expand=True)
        split_layout(layout)
        if light.type != "SUN":
            layout.label(text="Planelight renders Sun lamps only: this lamp is ignored",
                         icon="INFO")
            return
        col = layout.column()
        col.prop(light, "color")
        col.prop(light, "energy", text="Strength")
        col.prop(light, "angle")


CLASSES = (
    PLANELIGHT_RENDER_PT_sampling,
    PLANELIGHT_RENDER_PT_light_paths,
    PLANELIGHT_RENDER_PT_environment,
    PLANELIGHT_RENDER_PT_performance,
    PLANELIGHT_RENDER_PT_developer,
)

# Blender panels shown for every "generic" engine (they list BLENDER_RENDER),
# minus the ones that describe features Planelight does not have.
_GENERIC_MARKER = "BLENDER_RENDER"
_EXCLUDE_PREFIXES = (
    "DATA_PT_light",                       # type only: PLANELIGHT_DATA_PT_light replaces it
    "RENDER_PT_freestyle", "VIEWLAYER_PT_freestyle", "MATERIAL_PT_freestyle",
    "RENDER_PT_gpencil", "RENDER_PT_grease_pencil", "RENDER_PT_simplify",
    "RENDER_PT_stereoscopy", "RENDER_PT_output_views", "EEVEE_MATERIAL_PT_viewport_settings",
)
# EEVEE-only panels that just show the node tree's surface inputs, useful to
# edit materials and worlds without the node editor.
_EXTRA_PANELS = (
    "DATA_PT_context_light",
    "EEVEE_MATERIAL_PT_context_material",
    "EEVEE_MATERIAL_PT_surface",
    "EEVEE_WORLD_PT_surface",
)

_patched = []   # panel classes we added ENGINE_ID to, so unregister undoes exactly that


def _blender_panels():
    for name in dir(bpy.types):
        cls = getattr(bpy.types, name, None)
        engines = getattr(cls, "COMPAT_ENGINES", None)
        if not isinstance(engines, set) or not cls.__module__.startswith("bl_ui"):
            continue
        if name in _EXTRA_PANELS:
            yield cls
        elif _GENERIC_MARKER in engines and not name.startswith(_EXCLUDE_PREFIXES):
            yield cls


# Panels outside Render Properties (they draw other data than scene.planelight).
DATA_CLASSES = (PLANELIGHT_DATA_PT_light,)


def register():
    for cls in CLASSES + DATA_CLASSES:
        bpy.utils.register_class(cls)
    for cls in _blender_panels():
        if ENGINE_ID not in cls.COMPAT_ENGINES:
            cls.COMPAT_ENGINES.add(ENGINE_ID)
            _patched.append(cls)


def unregister():
    while _patched:
        _patched.pop().COMPAT_ENGINES.discard(ENGINE_ID)
    for cls in reversed(CLASSES + DATA_CLASSES):
        bpy.utils.unregister_class(cls)

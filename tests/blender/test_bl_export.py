"""Registration, settings and the exporter (depsgraph -> SceneData), under bpy."""
import math
import os

import numpy as np
import pytest

import bpy
from mathutils import Vector

import bl_scene as S
from scenekit import primitives as P


@pytest.fixture
def pl(planelight_addon):
    return planelight_addon


def export(scene=None, **kw):
    from planelight.engine.export import export_scene
    scene = scene or bpy.context.scene
    return export_scene(bpy.context.evaluated_depsgraph_get(), scene, **kw)


def basic_scene():
    scene = S.fresh()
    S.add_camera(scene, (0, -6, 1), (0, 0, 0.5))
    S.world_color(scene, (0.5, 0.5, 0.5))
    return scene


# ---------------------------------------------------------------------------
# registration and settings

def test_engine_registered_and_reregisters(pl):
    scene = S.fresh()
    scene.render.engine = "PLANELIGHT"
    assert scene.render.engine == "PLANELIGHT"
    engine_cls = pl.engine.render_engine.PlanelightRenderEngine
    assert engine_cls.is_registered and engine_cls.bl_label == "Planelight"
    assert engine_cls.bl_idname == "PLANELIGHT"
    pl.unregister()
    try:
        with pytest.raises(TypeError):
            scene.render.engine = "PLANELIGHT"
        assert not hasattr(bpy.types.Scene, "planelight")
        assert "PLANELIGHT" not in bpy.types.RENDER_PT_format.COMPAT_ENGINES
        assert not engine_cls.is_registered
        assert not pl.ui.panels.PLANELIGHT_RENDER_PT_sampling.is_registered
        leftovers = [n for n in dir(bpy.types)
                     if "PLANELIGHT" in getattr(getattr(bpy.types, n), "COMPAT_ENGINES", ())]
        assert leftovers == []
    finally:
        pl.register()
    scene.render.engine = "PLANELIGHT"
    assert scene.render.engine == "PLANELIGHT"
    assert "PLANELIGHT" in bpy.types.RENDER_PT_format.COMPAT_ENGINES
    assert "PLANELIGHT" in bpy.types.RENDER_PT_color_management.COMPAT_ENGINES
    assert "PLANELIGHT" in bpy.types.DATA_PT_lens.COMPAT_ENGINES
    assert engine_cls.is_registered
    assert pl.ui.panels.PLANELIGHT_RENDER_PT_sampling.is_registered


def test_settings_defaults_match_core(pl):
    from planelight.engine.core.settings import RenderSettings
    scene = S.fresh()
    got = scene.planelight.to_render_settings()
    assert got == RenderSettings()
    # enum items keep explicit, stable indices (saved files store them)
    prop = pl.ui.properties.PlanelightRenderSettings.bl_rna.properties
    assert [(i.identifier, i.value) for i in prop["method"].enum_items] == \
        [("PATH", 0), ("LIGHT", 1), ("BIDIR", 2), ("VCM", 3)]
    assert [i.identifier for i in prop["plane_domain"].enum_items] == ["DISK", "RECT", "HULL", "BOXES"]
    assert [i.identifier for i in prop["direction_sampling"].enum_items] == \
        ["UNIFORM", "LUMINANCE", "PRODUCT"]


def test_panels_poll_on_engine(pl):
    scene = S.fresh()

    class Ctx:
        engine = "PLANELIGHT"
    assert pl.ui.panels.PLANELIGHT_RENDER_PT_sampling.poll(Ctx)
    Ctx.engine = "CYCLES"
    assert not pl.ui.panels.PLANELIGHT_RENDER_PT_environment.poll(Ctx)
    assert scene.planelight.method == "BIDIR"


class _FakeLayout:
    """Records what a panel's draw() asks for."""

    def __init__(self, log):
        self.log = log
        self.active = True
        self.use_property_split = self.use_property_decorate = False

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties, name
        self.log.append((name, self.active))

    def column(self, **kw):
        col = _FakeLayout(self.log)
        col.active = self.active
        return col

    row = column


def _drawn(pl):
    """{setting: drawn active} of every panel, drawn for the current scene."""
    log = []
    for cls in pl.ui.panels.CLASSES:
        cls.draw(type("P", (), {"layout": _FakeLayout(log)})(), bpy.context)
    return dict(log)


def test_panels_draw_every_setting(pl):
    scene = S.fresh()
    drawn = {}
    for method in ("PATH", "LIGHT", "BIDIR", "VCM"):
        scene.planelight.method = method
        drawn[method] = _drawn(pl)
    names = set(pl.ui.properties.PlanelightRenderSettings.__annotations__)
    assert set(drawn["PATH"]) == names
    # plane sampling settings are greyed out unless the light tracer is chosen
    assert drawn["PATH"]["plane_domain"] is False and drawn["LIGHT"]["plane_domain"] is True
    assert drawn["BIDIR"]["plane_domain"] is True
    # BIDIR's developer settings sit in their own closed panel, active only for BIDIR
    assert drawn["BIDIR"]["bidir_strategy_images"] is True
    assert drawn["LIGHT"]["bidir_strategy_images"] is False
    assert drawn["PATH"]["samples"] is True
    # the merge radius and its shrink rate are active for VCM only
    assert drawn["VCM"]["vcm_radius"] is True and drawn["VCM"]["vcm_alpha"] is True
    assert drawn["BIDIR"]["vcm_radius"] is False
    assert drawn["VCM"]["plane_domain"] is True
    # the fixed light fraction is greyed out while BIDIR chooses it (the default)
    assert drawn["BIDIR"]["bidir_light_auto"] is True
    assert drawn["BIDIR"]["bidir_light_fraction"] is False


def test_light_fraction_setting_reaches_the_core(pl):
    scene = S.fresh()
    p = scene.planelight
    assert p.to_render_settings().bidir_light_fraction < 0          # automatic
    p.bidir_light_auto = False
    p.bidir_light_fraction = 0.25
    assert p.to_render_settings().bidir_light_fraction == 0.25
    p.method = "BIDIR"
    assert _drawn(pl)["bidir_light_fraction"] is True


def test_camera_samples_setting_reaches_the_core(pl):
    p = S.fresh().planelight
    assert p.to_render_settings().bidir_camera_samples == 0         # automatic
    p.bidir_camera_samples = 4
    assert p.to_render_settings().bidir_camera_samples == 4
    p.method = "BIDIR"
    assert _drawn(pl)["bidir_camera_samples"] is True


def test_manifest():
    import tomllib
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    with open(os.path.join(root, "blender_manifest.toml"), "rb") as f:
        m = tomllib.load(f)
    assert m["schema_version"] == "1.0.0" and m["id"] == "planelight"
    assert m["type"] == "add-on" and m["blender_version_min"] == "4.2.0"
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]


# ---------------------------------------------------------------------------
# geometry

def _cube_scene(smooth, scale=(1, 1, 1), rotation=(0, 0, 0)):
    scene = basic_scene()
    cube = S.add_cube(scene, smooth=smooth)
    cube.scale = scale
    cube.rotation_euler = rotation
    cube.location = (0.5, 0.25, 1.0)
    return scene, cube


def test_flat_cube_corner_normals(pl):
    scene, cube = _cube_scene(smooth=False, scale=(2, 1, 0.5), rotation=(0, 0, 0.3))
    d = export(scene)
    assert d.num_triangles == 12 and d.normals.shape == (12, 3, 3)
    p = d.vertices[d.triangles].astype(np.float64)
    ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    # flat shading: every corner normal is the (outward) face normal, in world space
    assert np.allclose(d.normals, ng[:, None, :], atol=1e-5)
    centre = np.array([0.5, 0.25, 1.0])
    assert (np.einsum("ij,ij->i", ng, p.mean(1) - centre) > 0).all()
    # world-space vertices: the object matrix is applied
    M = np.array(cube.matrix_world)
    corners = (M[:3, :3] @ np.array([[1, 1, 1], [-1, -1, -1]]).T).T + M[:3, 3]
    for c in corners:
        assert np.min(np.linalg.norm(d.vertices - c, axis=1)) < 1e-5


def test_smooth_cube_corner_normals(pl):
    scene, cube = _cube_scene(smooth=True, scale=(2, 1, 1))
    d = export(scene)
    p = d.vertices[d.triangles].astype(np.float64)
    local = (p - np.array([0.5, 0.25, 1.0])) / np.array([2, 1, 1])   # (+-1, +-1, +-1)
    # smooth: local normal (+-1,+-1,+-1)/sqrt3, to world by the inverse transpose
    want = local / np.array([2, 1, 1])
    want /= np.linalg.norm(want, axis=2, keepdims=True)
    assert np.allclose(d.normals, want, atol=1e-5)
    assert np.allclose(np.linalg.norm(d.normals, axis=2), 1, atol=1e-6)


def test_modifiers_and_instances_are_exported(pl):
    scene = basic_scene()
    cube = S.add_cube(scene, size=0.5)
    arr = cube.modifiers.new("Array", "ARRAY")
    arr.count = 3
    # a second object sharing the mesh (linked duplicate) and a collection instance
    dup = bpy.data.objects.new("Dup", cube.data)
    scene.collection.objects.link(dup)
    dup.location = (0, 0, 3)
    coll = bpy.data.collections.new("Inst")
    ob = S.add_cube(scene, "InCollection", size=0.25)
    scene.collection.objects.unlink(ob)
    coll.objects.link(ob)
    empty = bpy.data.objects.new("Instancer", None)
    empty.instance_type = "COLLECTION"
    empty.instance_collection = coll
    empty.location = (-3, 0, 0)
    scene.collection.objects.link(empty)
    d = export(scene)
    assert d.num_triangles == 12 * 3 + 12 + 12
    assert len(d.object_names) == 3
    inst = [i for i, n in enumerate(d.object_names) if n.startswith("InCollection")]
    assert inst, d.object_names
    pv = d.vertices[d.triangles[d.object_id == inst[0]]].reshape(-1, 3)
    assert np.allclose(pv.mean(0), (-3, 0, 0), atol=1e-5)
    assert d.object_bounds().shape == (3, 2, 3)


def test_geometry_nodes_instances_of_different_meshes(pl):
    scene = basic_scene()
    base = S._mesh_object(scene, "GN", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    ng = bpy.data.node_groups.new("Scatter", "GeometryNodeTree")
    ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    ng.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    n = ng.nodes
    gi, go = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
    line = n.new("GeometryNodeMeshLine")
    line.inputs["Count"].default_value = 3
    cube, ico = n.new("GeometryNodeMeshCube"), n.new("GeometryNodeMeshIcoSphere")
    a, b = n.new("GeometryNodeInstanceOnPoints"), n.new("GeometryNodeInstanceOnPoints")
    join = n.new("GeometryNodeJoinGeometry")
    for iop, shape in ((a, cube), (b, ico)):
        ng.links.new(line.outputs[0], iop.inputs["Points"])
        ng.links.new(shape.outputs[0], iop.inputs["Instance"])
        ng.links.new(iop.outputs[0], join.inputs[0])
    ng.links.new(gi.outputs[0], join.inputs[0])
    ng.links.new(join.outputs[0], go.inputs[0])
    base.modifiers.new("GN", "NODES").node_group = ng
    d = export(scene)
    # the base triangle, 3 cubes (12 triangles) and 3 icospheres (20)
    assert d.num_triangles == 1 + 3 * 12 + 3 * 20
    sizes = sorted(int((d.object_id == i).sum()) for i in range(len(d.object_names)))
    assert sizes == [1, 12, 12, 12, 20, 20, 20]


def test_curves_text_metaballs_export_once_and_others_warn(pl):
    scene = basic_scene()
    txt = bpy.data.objects.new("Txt", bpy.data.curves.new("Txt", "FONT"))
    cu = bpy.data.curves.new("Tube", "CURVE")
    cu.bevel_depth = 0.1
    sp = cu.splines.new("POLY")
    sp.points.add(2)
    for i, p in enumerate(sp.points):
        p.co = (i, 0, 0, 1)
    tube = bpy.data.objects.new("Tube", cu)
    mb = bpy.data.metaballs.new("Blob")
    mb.elements.new()
    blob = bpy.data.objects.new("Blob", mb)
    hair = bpy.data.objects.new("Hair", bpy.data.hair_curves.new("Hair"))
    for ob in (txt, tube, blob, hair):
        scene.collection.objects.link(ob)
    d = export(scene)
    assert sorted(d.object_names) == ["Blob", "Tube", "Txt"]          # each exactly once
    dg = bpy.context.evaluated_depsgraph_get()
    for ob in (txt, tube, blob):
        me = ob.evaluated_get(dg).to_mesh()
        me.calc_loop_triangles()
        n = len(me.loop_triangles)
        ob.evaluated_get(dg).to_mesh_clear()
        got = int((d.object_id == d.object_names.index(ob.name)).sum())
        assert 0 < got <= n and got >= n - 8, (ob.name, got, n)       # minus degenerate ones
    assert any("'Hair' (hair curves)" in w for w in d.warnings)


def test_mirrored_object_keeps_normals_and_winding_consistent(pl):
    scene = basic_scene()
    cube = S.add_cube(scene, smooth=False)
    cube.scale = (-1, 1, 1)
    d = export(scene)
    p = d.vertices[d.triangles].astype(np.float64)
    ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    assert np.allclose(d.normals, ng[:, None, :], atol=1e-5)
    assert (np.einsum("ij,ij->i", ng, p.mean(1)) > 0).all()       # still outward


# ---------------------------------------------------------------------------
# materials

def test_material_mapping(pl):
    from planelight.engine.core.scene_data import DIFFUSE, GLASS, MIRROR
    scene = basic_scene()
    cases = [
        ("Diff", S.material("Diff", "DIFFUSE", (0.2, 0.4, 0.6)), DIFFUSE, (0.2, 0.4, 0.6), None),
        ("Mirr", S.material("Mirr", "GLOSSY", (0.9, 0.8, 0.7), Roughness=0.0), MIRROR,
         (0.9, 0.8, 0.7), None),
        ("Glass", S.material("Glass", "GLASS", (1, 1, 1), IOR=1.5, Roughness=0.0), GLASS,
         (1, 1, 1), 1.5),
        ("PDiff", S.material("PDiff", "PRINCIPLED", (0.3, 0.3, 0.1)), DIFFUSE, (0.3, 0.3, 0.1), None),
        ("PMetal", S.material("PMetal", "PRINCIPLED", (0.9, 0.5, 0.2), Metallic=1.0,
                              Roughness=0.0), MIRROR, (0.9, 0.5, 0.2), None),
        ("PGlass", S.material("PGlass", "PRINCIPLED", (1, 1, 1), **{"Transmission Weight": 1.0,
                                                                     "IOR": 1.33}),
         GLASS, (1, 1, 1), 1.33),
        ("Emit", S.material("Emit", "ShaderNodeEmission"), DIFFUSE, (0.8, 0.8, 0.8), None),
    ]
    for i, (name, mat, _, _, _) in enumerate(cases):
        S.assign(S.add_cube(scene, "Ob" + name, location=(3 * i, 0, 0), size=0.5), mat)
    # an object without material and a material with an empty node tree
    S.add_cube(scene, "NoMat", location=(0, 5, 0), size=0.5)
    empty = bpy.data.materials.new("EmptyTree")
    empty.node_tree.nodes.clear()
    S.assign(S.add_cube(scene, "ObEmpty", location=(0, 8, 0), size=0.5), empty)
    d = export(scene)
    m = d.materials
    for name, _, kind, color, ior in cases:
        k = m.names.index(name)
        assert m.kind[k] == kind, name
        assert np.allclose(m.color[k], color, atol=1e-6), name
        if ior is not None:
            assert m.ior[k] == pytest.approx(ior, abs=1e-6)
    # each object's triangles point at its own material
    for name, *_ in cases:
        ob = d.object_names.index("Ob" + name)
        assert set(d.material[d.object_id == ob]) == {m.names.index(name)}
    gray = m.names.index("<default gray>")
    assert np.allclose(m.color[gray], 0.8) and m.kind[gray] == DIFFUSE
    assert set(d.material[d.object_id == d.object_names.index("NoMat")]) == {gray}
    k_empty = m.names.index("EmptyTree")
    assert np.allclose(m.color[k_empty], 0.8) and m.kind[k_empty] == DIFFUSE
    text = "\n".join(d.warnings)
    assert "'Emit'" in text and "ShaderNodeEmission" in text and "gray diffuse 0.8" in text
    assert "'EmptyTree'" in text


def test_rough_glossy_and_metal_are_ggx(pl):
    from planelight.engine.core.scene_data import GLOSSY, MIRROR
    scene = basic_scene()
    cases = [("Rough", S.material("Rough", "GLOSSY", (0.9, 0.6, 0.3), Roughness=0.3,
                                  distribution="GGX"), GLOSSY, 0.3),
             ("Multi", S.material("Multi", "GLOSSY", Roughness=0.5, distribution="MULTI_GGX"),
              GLOSSY, 0.5),
             ("Beck", S.material("Beck", "GLOSSY", Roughness=0.5, distribution="BECKMANN"),
              GLOSSY, 0.5),
             ("Sharp", S.material("Sharp", "GLOSSY", Roughness=0.005), MIRROR, 0.0),
             ("PRough", S.material("PRough", "PRINCIPLED", (0.9, 0.5, 0.2), Metallic=1.0,
                                   Roughness=0.4, distribution="GGX"), GLOSSY, 0.4)]
    for i, (name, mat, _, _) in enumerate(cases):
        S.assign(S.add_cube(scene, "Ob" + name, location=(3 * i, 0, 0), size=0.5), mat)
    d = export(scene)
    m = d.materials
    for name, _, kind, rough in cases:
        k = m.names.index(name)
        assert m.kind[k] == kind, name
        assert m.roughness[k] == pytest.approx(rough, abs=1e-6), name
    assert np.allclose(m.color[m.names.index("Rough")], (0.9, 0.6, 0.3), atol=1e-6)
    text = "\n".join(d.warnings)
    assert "'Multi'" in text and "Multiscatter GGX" in text
    assert "'Beck'" in text and "BECKMANN" in text
    assert "'Rough'" not in text and "'PRough'" not in text and "'Sharp'" not in text


def test_lamps_are_warned_about(pl):
    scene = basic_scene()
    lamp = bpy.data.objects.new("KeyLight", bpy.data.lights.new("KeyLight", "POINT"))
    scene.collection.objects.link(lamp)
    S.add_cube(scene)
    d = export(scene)
    assert any("'KeyLight'" in w and "ignored" in w for w in d.warnings)


# ---------------------------------------------------------------------------
# camera

@pytest.mark.parametrize("fit,shift,pct,aspect,res", [
    ("AUTO", (0.0, 0.0), 100, (1, 1), (48, 36)),
    ("VERTICAL", (0.2, -0.1), 50, (1, 1), (64, 40)),
    ("HORIZONTAL", (0.0, 0.15), 100, (2, 1), (30, 50)),
])
def test_camera_projection_matches_blender(pl, fit, shift, pct, aspect, res):
    from bpy_extras.object_utils import world_to_camera_view
    scene = basic_scene()
    scene.render.resolution_x, scene.render.resolution_y = res
    scene.render.resolution_percentage = pct
    scene.render.pixel_aspect_x, scene.render.pixel_aspect_y = aspect
    cam = scene.camera
    cam.data.sensor_fit = fit
    cam.data.shift_x, cam.data.shift_y = shift
    cam.data.lens = 28
    cam.scale = (2, 2, 2)                      # must be removed from cam_to_world
    d = export(scene)
    c = d.camera
    assert (c.width, c.height) == (res[0] * pct // 100, res[1] * pct // 100)
    assert np.allclose(c.cam_to_world[:3, :3] @ c.cam_to_world[:3, :3].T, np.eye(3), atol=1e-6)
    rng = np.random.default_rng(1)
    pts = rng.uniform([-3, -2, -2], [3, 3, 3], size=(20, 3))
    w2c = np.linalg.inv(c.cam_to_world)
    for p in pts:
        pc = w2c @ np.append(p, 1.0)
        if pc[2] > -0.5:
            continue
        clip = c.projection @ pc
        ndc = clip[:2] / clip[3]
        want = world_to_camera_view(scene, cam, Vector(p))
        assert np.allclose((ndc + 1) / 2, (want.x, want.y), atol=1e-5)


def test_orthographic_camera_projection_matches_blender(pl):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    from planelight.engine.core.camera import Camera
    scene = basic_scene()
    scene.camera.data.type = "ORTHO"
    scene.camera.data.ortho_scale = 5.0
    scene.camera.data.shift_x = 0.1
    c = export(scene).camera
    cam = Camera(c)
    assert cam.orthographic
    pts = np.random.default_rng(2).uniform([-2, -2, -1], [2, 2, 2], size=(20, 3))
    pix, ok, _, _, _ = cam.project(pts)
    for p, k, inside in zip(pts, pix, ok):
        want = world_to_camera_view(scene, scene.camera, Vector(p))
        fx, fy = want.x * c.width, want.y * c.height
        if 0 < fx < c.width and 0 < fy < c.height:
            assert inside and k == int(fy) * c.width + int(fx)


def test_panoramic_camera_is_refused(pl):
    from planelight.engine.core.scene_data import SceneError
    scene = basic_scene()
    scene.camera.data.type = "PANO"
    with pytest.raises(SceneError, match="panoramic"):
        export(scene)


# ---------------------------------------------------------------------------
# world

def test_environment_image_orientation_and_mapping(pl):
    scene = basic_scene()
    img, rgb = S.synthetic_env_image()
    S.world_image(scene, img, strength=2.0, rotation=(0, 0, math.pi / 2),
                  interpolation="Closest")
    env = export(scene).environment
    assert env.image.shape == rgb.shape and env.image.dtype == np.float32
    assert np.allclose(env.image, rgb, atol=1e-6)         # row 0 is the top row
    assert env.strength == 2.0 and np.allclose(env.color, 1.0)
    assert env.interpolation == "Closest"
    # POINT mapping rotates the lookup: +X -> +Y for 90 degrees about Z
    assert np.allclose(env.mapping @ [1, 0, 0], [0, 1, 0], atol=1e-6)
    assert np.allclose(env.mapping @ [0, 0, 1], [0, 0, 1], atol=1e-6)


@pytest.mark.parametrize("vtype,want", [
    ("POINT", [0, 1, 0]), ("VECTOR", [0, 1, 0]), ("TEXTURE", [0, -1, 0]), ("NORMAL", [0, 1, 0])])
def test_mapping_vector_types(pl, vtype, want):
    scene = basic_scene()
    img, _ = S.synthetic_env_image()
    S.world_image(scene, img, rotation=(0, 0, math.pi / 2), vector_type=vtype)
    env = export(scene).environment
    assert np.allclose(env.mapping @ [1, 0, 0], want, atol=1e-6)


def test_sunrise_hdri_reads(pl):
    path = os.path.join(bpy.utils.system_resource("DATAFILES"), "studiolights", "world",
                        "sunrise.exr")
    scene = basic_scene()
    S.world_image(scene, bpy.data.images.load(path))
    data = export(scene)
    env = data.environment
    assert env.image.shape == (512, 1024, 3)
    assert np.isfinite(env.image).all() and env.image.max() > 1e4      # the sun
    # Its 358 texels of compression noise (down to -7e-4) are clamped silently.
    assert env.image.min() >= 0.0
    assert not [w for w in data.warnings if "negative" in w], data.warnings
    # the sun is above the horizon: its row lies in the top half
    assert np.unravel_index(np.argmax(env.image.sum(2)), env.image.shape[:2])[0] < 256


# ---------------------------------------------------------------------------
# bad input: clear reports, no crash

def test_no_camera_is_a_scene_error(pl):
    from planelight.engine.core.scene_data import SceneError
    scene = S.fresh()
    S.add_cube(scene)
    with pytest.raises(SceneError, match="no camera"):
        export(scene)


def test_empty_scene_is_valid(pl):
    scene = basic_scene()
    d = export(scene)
    assert d.num_triangles == 0 and d.vertices.shape == (0, 3)
    assert d.normals.shape == (0, 3, 3) and d.material.shape == (0,)
    assert any("scene has no geometry" in w for w in d.warnings)


def test_world_without_nodes_uses_world_color(pl):
    scene = basic_scene()
    scene.world.node_tree.nodes.clear()
    scene.world.color = (0.1, 0.2, 0.3)
    env = export(scene).environment
    assert np.allclose(env.color, (0.1, 0.2, 0.3), atol=1e-6) and env.image is None
    w = [x for x in export(scene).warnings if "has no nodes" in x]
    assert w and scene.world.name in w[0]


def test_no_world_is_black_with_warning(pl):
    scene = basic_scene()
    scene.world = None
    d = export(scene)
    assert d.environment.strength * np.max(d.environment.color) == 0
    assert any("no world" in w for w in d.warnings)


def test_missing_image_file_falls_back(pl, tmp_path):
    scene = basic_scene()
    img = bpy.data.images.new("ghost", 8, 4, float_buffer=True)
    img.source = "FILE"
    img.filepath = str(tmp_path / "does_not_exist.exr")
    S.world_image(scene, img)
    bg = next(n for n in scene.world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (0.3, 0.6, 0.9, 1)
    d = export(scene)
    assert d.environment.image is None
    assert np.allclose(d.environment.color, (0.3, 0.6, 0.9), atol=1e-6)
    w = [x for x in d.warnings if "does_not_exist.exr" in x]
    assert w and "Background color" in w[0]


def test_unsupported_world_node_is_named(pl):
    scene = basic_scene()
    nt = scene.world.node_tree
    sky = nt.nodes.new("ShaderNodeTexSky")
    bg = next(n for n in nt.nodes if n.type == "BACKGROUND")
    nt.links.new(sky.outputs[0], bg.inputs["Color"])
    d = export(scene)
    assert any(sky.name in w and "ShaderNodeTexSky" in w for w in d.warnings)
    assert d.environment.image is None


def _broken_mesh_scene(points, faces):
    scene = basic_scene()
    S.add_cube(scene, location=(0, 0, 3), size=0.5)              # something valid too
    S._mesh_object(scene, "Broken", points, faces)
    return scene


def test_nan_vertices_are_dropped(pl):
    nan = float("nan")
    pts = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (nan, 0, 0), (2, 2, float("inf"))]
    scene = _broken_mesh_scene(pts, [(0, 1, 2), (0, 1, 3), (1, 2, 4), (3, 4, 0)])
    d = export(scene)
    assert d.num_triangles == 12 + 1
    assert np.isfinite(d.vertices).all() and np.isfinite(d.normals).all()
    assert any("Dropped 3 triangle(s) with NaN" in w for w in d.warnings), d.warnings


def test_degenerate_triangles_are_dropped(pl):
    pts = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (2, 0, 0), (0, 0, 0.0), (3, 3, 3)]
    # (0,1,3): collinear; (0,4,2): repeated position; (5,5,5)-like collapse via 3 collinear
    scene = _broken_mesh_scene(pts, [(0, 1, 2), (0, 1, 3), (0, 4, 2)])
    d = export(scene)
    assert d.num_triangles == 12 + 1
    assert np.isfinite(d.normals).all()
    assert any("Dropped 2 degenerate" in w for w in d.warnings), d.warnings


def test_export_can_be_cancelled_and_reports_progress(pl):
    from planelight.engine.export import ExportCancelled
    scene = basic_scene()
    for i in range(5):
        S.add_cube(scene, f"C{i}", location=(i, 0, 0), size=0.3)
    with pytest.raises(ExportCancelled):
        export(scene, cancel=lambda: True)
    seen = []
    export(scene, progress=lambda f, s: seen.append((f, s)))
    assert seen and seen[-1][0] == 1.0 and seen[-1][1].endswith("objects")
    assert "/" in seen[-1][1]


# ---------------------------------------------------------------------------
# per-polygon material slots, hidden objects, textured inputs, depth of field

def test_per_polygon_material_slots(pl):
    """A cube with four slots: two mesh-linked, one empty, one linked to the
    object (overriding the mesh's); faces pick their slot by material_index,
    and an index past the last slot uses the last one (as Cycles clamps)."""
    from planelight.engine.core.scene_data import DIFFUSE
    scene = basic_scene()
    cube = S.add_cube(scene, "Slotted")
    red = S.material("Red", "DIFFUSE", (0.8, 0.1, 0.1))
    green = S.material("Green", "DIFFUSE", (0.1, 0.8, 0.1))
    blue = S.material("Blue", "DIFFUSE", (0.1, 0.1, 0.8))
    on_mesh = S.material("OnMesh", "DIFFUSE", (0.5, 0.5, 0.0))
    me = cube.data
    me.materials.append(red)
    me.materials.append(green)
    me.materials.append(None)              # an empty slot
    me.materials.append(on_mesh)
    cube.material_slots[3].link = "OBJECT"
    cube.material_slots[3].material = blue  # the object's material wins in slot 3
    # faces of add_cube: -Z, +Z, -Y, +X, +Y, -X
    index = [0, 1, 1, 2, 3, 9]             # 9: past the last slot
    for poly, k in zip(me.polygons, index):
        poly.material_index = k
    d = export(scene)
    m = d.materials
    want = {(0, 0, -1): "Red", (0, 0, 1): "Green", (0, -1, 0): "Green",
            (1, 0, 0): "<default gray>", (0, 1, 0): "Blue", (-1, 0, 0): "Blue"}
    assert d.num_triangles == 12
    ng = np.cross(d.vertices[d.triangles[:, 1]] - d.vertices[d.triangles[:, 0]],
                  d.vertices[d.triangles[:, 2]] - d.vertices[d.triangles[:, 0]])
    ng = np.round(ng / np.linalg.norm(ng, axis=1, keepdims=True)).astype(int)
    for n, mid in zip(map(tuple, ng), d.material):
        assert m.names[mid] == want[n], (n, m.names[mid])
    assert "OnMesh" not in m.names                    # overridden in its only slot
    gray = m.names.index("<default gray>")
    assert m.kind[gray] == DIFFUSE and np.allclose(m.color[gray], 0.8)
    assert np.allclose(m.color[m.names.index("Blue")], (0.1, 0.1, 0.8))


def test_per_polygon_slots_check_sees_a_swap(pl):
    """The face-by-face check above is not vacuous: swapping two faces'
    material_index changes what it reads."""
    scene = basic_scene()
    cube = S.add_cube(scene, "Slotted")
    for mat in (S.material("A", "DIFFUSE"), S.material("B", "DIFFUSE")):
        cube.data.materials.append(mat)
    cube.data.polygons[0].material_index = 1
    d = export(scene)
    names = [d.materials.names[k] for k in d.material]
    assert names.count("B") == 2 and names.count("A") == 10


def _rendered_scene_data(pl, monkeypatch, scene):
    """The SceneData the exporter builds inside a real render (the render
    depsgraph: hide_render and view-layer visibility as a render sees them)."""
    eng = pl.engine.render_engine
    seen = []
    real = eng.export_scene

    def spy(*a, **k):
        seen.append(real(*a, **k))
        return seen[-1]
    monkeypatch.setattr(eng, "export_scene", spy)
    S.render_planelight(scene, samples=1)
    assert len(seen) == 1
    return seen[0]


def test_hidden_objects_follow_render_visibility(pl, monkeypatch):
    scene = basic_scene()
    scene.render.resolution_x, scene.render.resolution_y = 16, 12
    shown = ["Plain", "ViewportDisabled", "EyeHidden", "InViewportHiddenCollection"]
    hidden = ["RenderDisabled", "InRenderDisabledCollection", "InExcludedCollection"]
    obs = {}
    for i, name in enumerate(shown + hidden):
        obs[name] = S.add_cube(scene, name, location=(2 * i - 6, 3, 0), size=0.3)
    obs["ViewportDisabled"].hide_viewport = True          # monitor icon: still rendered
    obs["EyeHidden"].hide_set(True)                       # eye icon: still rendered
    obs["RenderDisabled"].hide_render = True              # camera icon: not rendered
    for cname, obname in (("ViewportOff", "InViewportHiddenCollection"),
                          ("RenderOff", "InRenderDisabledCollection"),
                          ("Excluded", "InExcludedCollection")):
        coll = bpy.data.collections.new(cname)
        scene.collection.children.link(coll)
        scene.collection.objects.unlink(obs[obname])
        coll.objects.link(obs[obname])
    bpy.data.collections["ViewportOff"].hide_viewport = True
    bpy.data.collections["RenderOff"].hide_render = True
    bpy.context.view_layer.layer_collection.children["Excluded"].exclude = True
    d = _rendered_scene_data(pl, monkeypatch, scene)
    assert sorted(d.object_names) == sorted(shown), d.object_names
    assert d.num_triangles == 12 * len(shown)
    # the check tells the depsgraphs apart: the viewport's shows another set
    viewport = export(scene).object_names
    assert "ViewportDisabled" not in viewport and "RenderDisabled" in viewport, viewport


def test_image_textures_are_exported(pl, tmp_path):
    """Image Textures into Diffuse / Glossy / Principled colour inputs become
    textures (per-material id, per-corner UVs of the named or render-active
    map, Mapping matrix, sRGB flag); a missing image keeps the warning
    (naming the material) and the socket's own value."""
    from planelight.engine.render_engine import texture_lines
    from planelight.engine.core.scene_data import DIFFUSE, GLOSSY
    scene = basic_scene()
    rgb = np.random.default_rng(0).uniform(0, 1, (6, 8, 3))
    packed = P.byte_image("Packed", rgb)                      # 8-bit sRGB, packed
    on_disk = P.byte_image("OnDisk", rgb, colorspace="Non-Color", pack=False)
    floating = P.image_from_pixels("Floaty", rgb)
    missing = bpy.data.images.new("Missing", 8, 4)
    missing.source = "FILE"
    missing.filepath = str(tmp_path / "planelight_missing.png")
    cases = [("TexDiffuse", packed, "DIFFUSE", {}, None),
             ("TexGlossy", on_disk, "GLOSSY", dict(Roughness=0.4), None),
             ("TexPrincipled", floating, "PRINCIPLED", {}, "Second"),
             ("TexMissing", missing, "DIFFUSE", {}, None)]
    for i, (name, img, kind, inputs, uv_map) in enumerate(cases):
        mapping = {"vector_type": "POINT", "Location": (0.25, 0.0, 0.0)} if name == "TexGlossy" else None
        mat = P.textured_material(name, img, kind, "Closest", "EXTEND", mapping=mapping,
                                  uv_map=uv_map, **inputs)
        ob = S.add_cube(scene, "Ob" + name, location=(3 * i, 0, 0), size=0.5)
        P.add_uvs(ob, "PLANAR", lo=(0, 0), hi=(1, 1), name="UVMap")
        P.add_uvs(ob, "PLANAR", lo=(5, 5), hi=(6, 6), name="Second")
        S.assign(ob, mat)
    d = export(scene)
    m = d.materials
    names = [t.name for t in d.textures]
    assert names == ["Packed", "OnDisk", "Floaty"], names
    k = {name: m.names.index(name) for name, *_ in cases}
    assert m.kind[k["TexDiffuse"]] == DIFFUSE and m.kind[k["TexGlossy"]] == GLOSSY
    assert [m.texture[k[n]] for n in ("TexDiffuse", "TexGlossy", "TexPrincipled", "TexMissing")] \
        == [0, 1, 2, -1]
    t0, t1, t2 = d.textures
    assert t0.srgb_encoded and not t1.srgb_encoded and not t2.srgb_encoded
    assert t0.interpolation == "Closest" and t0.extension == "EXTEND"
    # row 0 of the texels is the bottom row (image.pixels order); 8-bit values as stored
    assert np.allclose(t0.texels[0, :, :3], np.round(rgb[-1] * 255) / 255, atol=1e-6)
    assert np.allclose(t2.texels[..., :3], rgb[::-1], atol=1e-6)
    assert np.allclose(t1.mapping[:, 3], (0.25, 0, 0))
    # UVs: the render-active map, or the one the UV Map node names
    for name, lo in (("TexDiffuse", 0.0), ("TexPrincipled", 5.0)):
        ob = d.object_names.index("Ob" + name)
        uv = d.uvs[d.object_id == ob]
        assert uv.min() == pytest.approx(lo) and uv.max() == pytest.approx(lo + 1), name
    w = [x for x in d.warnings if "'TexMissing'" in x]
    assert len(w) == 1 and "could not be loaded" in w[0] and "own value" in w[0], d.warnings
    assert len([x for x in d.warnings if "Tex" in x and "Multiscatter" not in x]) == 1, d.warnings
    lines = texture_lines(d)
    assert len(lines) == 3 and "'Packed' 8x6" in lines[0] and "MiB" in lines[0], lines


def test_untextured_material_does_not_warn(pl):
    """The textured-input warning is not raised for constant inputs."""
    scene = basic_scene()
    S.assign(S.add_cube(scene), S.material("Plain", "PRINCIPLED", (0.6, 0.3, 0.1)))
    d = export(scene)
    assert not [w for w in d.warnings if "linked" in w], d.warnings


@pytest.mark.parametrize("use_dof", [True, False])
def test_camera_depth_of_field_is_warned_as_ignored(pl, monkeypatch, use_dof):
    scene = basic_scene()
    scene.render.resolution_x, scene.render.resolution_y = 16, 12
    S.add_cube(scene)
    cam = scene.camera.data
    cam.dof.use_dof = use_dof
    cam.dof.aperture_fstop = 1.4
    cam.dof.focus_distance = 3.0
    d = _rendered_scene_data(pl, monkeypatch, scene)
    dof = [w for w in d.warnings if "depth of field" in w]
    if use_dof:
        assert len(dof) == 1 and "'Camera'" in dof[0] and "pinhole" in dof[0], d.warnings
        reports = pl.engine.render_engine.LAST_REPORTS
        assert ("WARNING", f"Planelight: {dof[0]}") in reports, reports
    else:
        assert not dof, d.warnings

"""Image textures against Cycles (bpy): a textured quad and a textured sphere.

Both renderers see the same Blender scene under a uniform white world, so a
diffuse surface shows its texture almost directly.  Region means (4 x 6 grid)
agree within 4 combined standard errors (``bl_scene.agreement``) for Closest
and Linear, Repeat / Extend / Clip (the quad's UVs run from -0.3 to 1.3),
8-bit sRGB, 8-bit Non-Color and float images, packed and file images, and a
Mapping node.  Wrong variants, each in our scene only, must fail the same
check: V flipped (the image rows upside down), sRGB not decoded (the image
read as Non-Color) and texel centres off by half a texel (a Mapping shift of
half a texel on our side).
"""
import numpy as np
import pytest

import bl_scene as S
from scenekit import primitives as P

Z_MAX = 4.0
K = 3
SPP = 16
TW, TH = 8, 6               # texels: big enough on screen to test filtering
GRID = (4, 6)


def _pattern():
    """(TH, TW, 3) values in [0, 1], row 0 the top: distinct, mid-range colours."""
    rng = np.random.default_rng(12)
    return rng.uniform(0.1, 0.9, (TH, TW, 3)).astype(np.float32)


def _image(kind, flip=False, file=False):
    rgb = _pattern()
    if flip:
        rgb = rgb[::-1]
    name = f"tex_{kind}_{int(flip)}_{int(file)}"
    if kind == "float":
        return P.image_from_pixels(name, rgb)
    space = {"srgb": "sRGB", "noncolor": "Non-Color", "srgb_as_noncolor": "Non-Color"}[kind]
    return P.byte_image(name, rgb, colorspace=space, pack=not file)


def _scene(interp="Linear", ext="REPEAT", image="srgb", flip=False, file=False, mapping=None,
           offset=0.0):
    scene = S.fresh(36, 24)
    S.add_camera(scene, (0, -2.3, 2.6), (0, 0.1, 0.2), lens=30)
    S.world_color(scene, (1.0, 1.0, 1.0), 1.0)
    img = _image(image, flip, file)
    mp = dict(mapping) if mapping else None
    if offset:
        mp = mp or {"vector_type": "POINT"}
        mp["Location"] = (offset / TW, offset / TH, 0.0)
    quad = P.plane(scene, "Quad", half=1.5, z=0.0)       # its near edge below the frame
    P.add_uvs(quad, "PLANAR", lo=(-0.3, -0.3), hi=(1.3, 1.3))
    S.assign(quad, P.textured_material("QuadMat", img, "DIFFUSE", interp, ext, mapping=mp))
    ball = P.uv_sphere(scene, "Ball", (0.55, 0.3, 0.45), 0.42, 24, 12)
    P.add_uvs(ball, "SPHERE")
    S.assign(ball, P.textured_material("BallMat", img, "DIFFUSE", interp, ext, mapping=mp))
    return scene


CASES = {
    "closest_repeat_srgb": dict(interp="Closest"),
    "linear_repeat_srgb": dict(),
    "linear_extend_srgb": dict(ext="EXTEND"),
    "linear_clip_srgb": dict(ext="CLIP"),
    "closest_clip_srgb_file": dict(interp="Closest", ext="CLIP", file=True),
    "linear_repeat_noncolor": dict(image="noncolor"),
    "closest_extend_float": dict(interp="Closest", ext="EXTEND", image="float"),
    "linear_mapping": dict(mapping={"vector_type": "POINT", "Rotation": (0, 0, 0.4),
                                    "Scale": (1.7, 1.3, 1.0), "Location": (0.1, -0.2, 0)}),
}


def _renders(scene, engine):
    if engine == "cycles":
        return [S.render_cycles(scene, samples=SPP, seed=i) for i in range(K)]
    out = []
    for i in range(K):
        out.append(S.render_planelight(scene, samples=SPP, seed=50 + i))
        S.assert_clean_render(out[-1])
    return out


@pytest.fixture(scope="module")
def cycles_tex(planelight_addon):
    return {name: _renders(_scene(**kw), "cycles") for name, kw in CASES.items()}


def _z(ours, cyc):
    z, ma, mb, se = S.agreement(ours, cyc, *GRID)
    return z


@pytest.mark.parametrize("case", list(CASES))
def test_texture_matches_cycles(cycles_tex, case):
    z = _z(_renders(_scene(**CASES[case]), "planelight"), cycles_tex[case])
    assert z.max() < Z_MAX, (case, z.max())


@pytest.mark.parametrize("case,wrong", [
    ("linear_repeat_srgb", dict(flip=True)),                        # V flipped
    ("closest_repeat_srgb", dict(interp="Closest", image="srgb_as_noncolor")),   # not decoded
    ("closest_repeat_srgb", dict(interp="Closest", offset=0.5)),    # half-texel offset
    ("linear_repeat_srgb", dict(offset=0.5)),
])
def test_texture_check_catches_wrong_variant(cycles_tex, case, wrong):
    z = _z(_renders(_scene(**wrong), "planelight"), cycles_tex[case])
    assert z.max() > 3 * Z_MAX, (case, wrong, z.max())

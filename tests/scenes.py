"""Small scenes built from arrays for core tests (no bpy)."""
from __future__ import annotations

import numpy as np

from engine.core.scene_data import (CameraData, EnvironmentData, Materials, SceneData,
                               DIFFUSE, MIRROR, GLASS, GLOSSY)


def look_at(eye, target, up=(0, 0, 1), fov_deg=40.0, width=32, height=24):
    """CameraData like Blender's: looks down local -Z, horizontal fov, sensor fit AUTO."""
    eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    if np.linalg.norm(right) < 1e-9:
        right = np.cross((0, 1, 0), back)
    right /= np.linalg.norm(right)
    upv = np.cross(back, right)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = right, upv, back, eye
    t = np.tan(np.radians(fov_deg) / 2)
    aspect = width / height
    if aspect >= 1:
        sx, sy = 1 / t, aspect / t
    else:
        sx, sy = 1 / (t * aspect), 1 / t
    P = np.array([[sx, 0, 0, 0], [0, sy, 0, 0], [0, 0, -1.0002, -0.2], [0, 0, -1, 0]])
    return CameraData(cam_to_world=M, projection=P, width=width, height=height)


def uv_sphere(center=(0, 0, 0), radius=1.0, n_u=48, n_v=24):
    """Triangles and smooth (exact sphere) corner normals."""
    th = np.linspace(0, np.pi, n_v + 1)
    ph = np.linspace(0, 2 * np.pi, n_u + 1)[:-1]
    T, PH = np.meshgrid(th, ph, indexing="ij")
    n = np.stack([np.sin(T) * np.cos(PH), np.sin(T) * np.sin(PH), np.cos(T)], -1).reshape(-1, 3)
    V = n * radius + np.asarray(center, float)
    tris = []
    for i in range(n_v):
        for j in range(n_u):
            a, b = i * n_u + j, i * n_u + (j + 1) % n_u
            c, d = (i + 1) * n_u + j, (i + 1) * n_u + (j + 1) % n_u
            if i > 0:
                tris.append((a, c, b))
            if i < n_v - 1:
                tris.append((b, c, d))
    F = np.array(tris, np.int32)
    return V.astype(np.float32), F, n[F].astype(np.float32)


def quad(center=(0, 0, 0), size=1.0, normal_axis=2):
    h = size / 2
    c = np.asarray(center, float)
    if normal_axis == 2:
        V = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]]) + c
        nrm = (0, 0, 1)
    else:
        raise ValueError
    F = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    N = np.tile(np.asarray(nrm, np.float32), (2, 3, 1))
    return V.astype(np.float32), F, N


def box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    V = lo + c * (hi - lo)
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    F, N = [], []
    for f in faces:
        a, b, cc, d = f
        for tri in ((a, b, cc), (a, cc, d)):
            F.append(tri)
            p = V[list(tri)]
            nn = np.cross(p[1] - p[0], p[2] - p[0])
            N.append([nn / np.linalg.norm(nn)] * 3)
    return V.astype(np.float32), np.array(F, np.int32), np.array(N, np.float32)


def assemble(parts, camera, environment=None, materials=None):
    """parts: list of (V, F, N, material index)."""
    Vs, Fs, Ns, Ms, Os = [], [], [], [], []
    off = 0
    for k, (V, F, N, m) in enumerate(parts):
        Vs.append(V)
        Fs.append(F + off)
        Ns.append(N)
        Ms.append(np.full(len(F), m, np.int32))
        Os.append(np.full(len(F), k, np.int32))
        off += len(V)
    if materials is None:
        materials = Materials.default_gray()
    if environment is None:
        environment = EnvironmentData()
    return SceneData(
        vertices=np.concatenate(Vs) if Vs else np.zeros((0, 3), np.float32),
        triangles=np.concatenate(Fs) if Fs else np.zeros((0, 3), np.int32),
        normals=np.concatenate(Ns) if Ns else np.zeros((0, 3, 3), np.float32),
        material=np.concatenate(Ms) if Ms else np.zeros(0, np.int32),
        object_id=np.concatenate(Os) if Os else np.zeros(0, np.int32),
        object_names=[f"obj{k}" for k in range(len(parts))],
        materials=materials, camera=camera, environment=environment)


def materials(*entries):
    """entries: (kind, (r, g, b), ior[, roughness])."""
    return Materials(kind=np.array([e[0] for e in entries], np.int32),
                     color=np.array([e[1] for e in entries], float),
                     ior=np.array([e[2] if len(e) > 2 else 1.5 for e in entries], float),
                     names=[f"m{k}" for k in range(len(entries))],
                     roughness=np.array([e[3] if len(e) > 3 else 0.0 for e in entries], float))


def furnace_scene(albedo=0.8, width=24, height=18):
    V, F, N = uv_sphere(radius=1.0)
    cam = look_at((0, -4, 0), (0, 0, 0), fov_deg=40, width=width, height=height)
    mats = materials((DIFFUSE, (albedo,) * 3))
    return assemble([(V, F, N, 0)], cam, EnvironmentData(color=np.ones(3)), mats)


# ---------------------------------------------------------------------------
# The LIGHT-vs-PATH scene set (issue 3).  Each is small: 24x18 pixels.
def _env_sun(strength=1.0, sun=2000.0):
    from envmaps import sky_with_sun
    return EnvironmentData(image=sky_with_sun(sun_radiance=sun), strength=strength)


def _ground(size=6.0):
    return quad(size=size)


def scene_sun_diffuse(width=24, height=18):
    cam = look_at((0, -5, 2.5), (0, 0, 0.4), fov_deg=45, width=width, height=height)
    mats = materials((DIFFUSE, (0.7, 0.7, 0.7)), (DIFFUSE, (0.8, 0.3, 0.2)), (DIFFUSE, (0.2, 0.6, 0.8)))
    V, F, N = _ground()
    parts = [(V, F, N, 0)]
    parts.append((*box((-1.2, -0.4, 0), (-0.4, 0.4, 0.8)), 1))
    parts.append((*uv_sphere((0.8, 0.2, 0.5), 0.5, 24, 12), 2))
    return assemble(parts, cam, _env_sun(), mats)


def scene_mirror(width=24, height=18):
    cam = look_at((0, -4, 1.5), (0, 0, 0.6), fov_deg=40, width=width, height=height)
    mats = materials((DIFFUSE, (0.7, 0.7, 0.7)), (MIRROR, (0.9, 0.9, 0.9)), (DIFFUSE, (0.8, 0.2, 0.2)))
    V, F, N = _ground()
    parts = [(V, F, N, 0), (*uv_sphere((0, 0, 0.7), 0.7, 32, 16), 1),
             (*box((0.9, 0.5, 0), (1.5, 1.1, 0.6)), 2)]
    return assemble(parts, cam, _env_sun(sun=300.0), mats)


def scene_glass(width=24, height=18):
    cam = look_at((0, -4, 2), (0, 0, 0.5), fov_deg=40, width=width, height=height)
    mats = materials((DIFFUSE, (0.7, 0.7, 0.7)), (GLASS, (1.0, 1.0, 1.0), 1.5))
    V, F, N = _ground()
    parts = [(V, F, N, 0), (*uv_sphere((0, 0, 0.6), 0.6, 32, 16), 1)]
    return assemble(parts, cam, _env_sun(sun=300.0), mats)


def scene_flat(width=24, height=18):
    cam = look_at((0.5, -3, 2.5), (0, 0, 0), fov_deg=45, width=width, height=height)
    V, F, N = quad(size=2.0)
    return assemble([(V, F, N, 0)], cam, _env_sun(sun=300.0),
                    materials((DIFFUSE, (0.8, 0.8, 0.8))))


def scene_sparse(width=24, height=18, fov_deg=50):
    cam = look_at((0, -12, 1), (0, 0, 0), fov_deg=fov_deg, width=width, height=height)
    mats = materials((DIFFUSE, (0.8, 0.8, 0.8)), (DIFFUSE, (0.8, 0.5, 0.2)))
    parts = [(*uv_sphere((-4, 0, 0), 0.6, 24, 12), 0), (*box((3.4, -0.6, -0.6), (4.6, 0.6, 0.6)), 1)]
    return assemble(parts, cam, _env_sun(sun=300.0), mats)


def scene_occluder(width=24, height=18, sun=3000.0):
    """A small cube under a roof: the cube's box lies wholly under the roof."""
    cam = look_at((0, -3.5, 0.6), (0, 0, 0.3), fov_deg=45, width=width, height=height)
    mats = materials((DIFFUSE, (0.8, 0.8, 0.8)), (DIFFUSE, (0.8, 0.8, 0.8)), (DIFFUSE, (0.6, 0.6, 0.6)))
    V, F, N = quad(center=(0, 0, 1.2), size=2.4)
    parts = [(V, F, N, 0), (*box((-0.3, -0.3, 0.0), (0.3, 0.3, 0.6)), 1)]
    return assemble(parts, cam, _env_sun(sun=sun), mats)


def scene_caustic(width=24, height=18, sun=2.0e5, sun_cos=0.99995):
    """A glass ball lens above a diffuse plane under a small bright sun.

    The sun stands 60 degrees high behind the ball, so the focused caustic
    falls on the floor in front of it, in view; the sky is dim.  Light paths
    that reach the caustic are easy for LIGHT and nearly impossible for PATH.
    """
    from envmaps import sky_with_sun
    cam = look_at((0, -3.2, 2.0), (0, -0.3, 0.3), fov_deg=40, width=width, height=height)
    mats = materials((DIFFUSE, (0.8, 0.8, 0.8)), (GLASS, (1.0, 1.0, 1.0), 1.5))
    V, F, N = quad(size=5.0)
    img = sky_with_sun(h=256, w=512, sun_dir=(0.0, 0.5, 0.866), sun_radiance=sun, sun_cos=sun_cos)
    img = np.where(img > 100, img, img * 0.05).astype(np.float32)
    parts = [(V, F, N, 0), (*uv_sphere((0, 0, 0.65), 0.5, 64, 32), 1)]
    return assemble(parts, cam, EnvironmentData(image=img), mats)


def scene_caustic_glass(width=24, height=18, sun_cos=0.999, irradiance=63.0, viewer_r=0.3):
    """scene_caustic's ball lens and floor, with the caustic seen through a
    second glass ball (the viewer, radius 0.3) at 2 R from the caustic's
    centre on its line to the camera: a ball lens 2 R away images the
    caustic about 3x magnified, and a narrow camera (14 deg) looks at the
    viewer, so most pixels see camera, glass, floor, glass, sun (E S D S L):
    no connection reaches those paths, only merging and, by chance, the
    camera path hitting the sun.  The sun is larger than scene_caustic's
    (2.6 deg radius, about the same nominal irradiance) so that PATH, which
    reaches the sun through the lens by BSDF sampling, converges to a
    reference that does not merge.  The viewer is below the light from the
    lens and in front of the caustic, so it shades neither."""
    from envmaps import sky_with_sun
    sun = np.array((0.0, 0.5, 0.866))
    sun /= np.linalg.norm(sun)
    lens_c, lens_r, ior = np.array((0.0, 0.0, 0.65)), 0.5, 1.5
    focus = lens_c - sun * (ior * lens_r / (2 * (ior - 1)))      # a ball lens' focal length
    focus[2] = 0.0
    eye = np.array((0.0, -3.2, 2.0))
    to_eye = (eye - focus) / np.linalg.norm(eye - focus)
    viewer_c = focus + 2 * viewer_r * to_eye
    cam = look_at(eye, viewer_c, fov_deg=14, width=width, height=height)
    mats = materials((DIFFUSE, (0.8, 0.8, 0.8)), (GLASS, (1.0, 1.0, 1.0), ior))
    V, F, N = quad(size=5.0)
    radiance = irradiance / (2 * np.pi * (1 - sun_cos))
    img = sky_with_sun(h=256, w=512, sun_dir=tuple(sun), sun_radiance=radiance, sun_cos=sun_cos)
    img = np.where(img > 100, img, img * 0.05).astype(np.float32)
    parts = [(V, F, N, 0), (*uv_sphere(tuple(lens_c), lens_r, 64, 32), 1),
             (*uv_sphere(tuple(viewer_c), viewer_r, 48, 24), 1)]
    return assemble(parts, cam, EnvironmentData(image=img), mats)


def scene_bowl(width=24, height=18, rho=0.8, ring=14, n_u=128, n_v=64):
    """A diffuse unit sphere (albedo ``rho``, a thin shell) with the cap
    above ring ``ring`` of ``n_v`` cut away, under a uniform sky of radiance
    1, the camera above the opening looking in: every pixel sees the inside.

    The inside has a known answer.  From a point on a sphere every other
    patch of it subtends a form factor of its area / (4 pi R^2), so the open
    cap (a fraction f of the sphere) acts as a Lambertian emitter of radiance
    1 with form factor f everywhere inside, and the inside itself as one of
    form factor 1 - f: every inside point has the same radiance, and paths
    with k surface vertices give ``bowl_answer`` rho f (rho (1 - f))^(k - 1).
    And a merge is exact there: the part of a sphere within a ball of radius
    r about one of its points has area pi r^2 (photons within r of the
    opening's rim excepted)."""
    V, F, N = uv_sphere((0, 0, 0), 1.0, n_u, n_v)
    z_cut = np.cos(np.pi * ring / n_v)
    keep = ~(V[F][:, :, 2] >= z_cut - 1e-6).all(axis=1)
    cam = look_at((0, 0, 3.0), (0, 0, 0), fov_deg=24, width=width, height=height)
    sc = assemble([(V, F[keep], N[keep], 0)], cam, EnvironmentData(color=np.ones(3)),
                  materials((DIFFUSE, (rho,) * 3)))
    sc.bowl = dict(rho=rho, f=(1 - z_cut) / 2)
    return sc


def bowl_answer(scene, depths):
    """Radiance inside ``scene_bowl`` carried by paths of ``depths`` surface vertices."""
    rho, f = scene.bowl["rho"], scene.bowl["f"]
    return sum(rho * f * (rho * (1 - f)) ** (k - 1) for k in depths)


def scene_shading_normals(width=24, height=18):
    """A coarse ball (5 x 3 facets) with smooth normals filling the view:
    shading and geometric normals differ by up to ~40 degrees."""
    cam = look_at((0, -3, 1.2), (0, 0, 0.6), fov_deg=40, width=width, height=height)
    mats = materials((DIFFUSE, (0.7, 0.7, 0.7)), (DIFFUSE, (0.9, 0.9, 0.9)))
    V, F, N = quad(size=6.0)
    parts = [(V, F, N, 0), (*uv_sphere((0, 0, 0.8), 0.8, 5, 3), 1)]
    return assemble(parts, cam, EnvironmentData(image=_soft_sky()), mats)


def _soft_sky(h=32, w=64):
    from envmaps import sky_with_sun
    img = sky_with_sun(h=h, w=w, sun_radiance=1.0, sun_cos=1.1)      # no sun disk
    return (img * np.float32(2.0)).astype(np.float32)


def scene_under_water(width=24, height=18, ior=1.33):
    """The camera inside a glass (water) block, looking down at a diffuse floor
    inside it; light enters through the block's faces.  Radiance inside is eta^2
    times the radiance outside; a light tracer gets that from the photon
    density alone, a path tracer from the 1/eta^2 factor of refraction."""
    cam = look_at((0, -1.2, 1.2), (0, 0.3, 0), fov_deg=50, width=width, height=height)
    mats = materials((DIFFUSE, (0.8, 0.8, 0.8)), (GLASS, (1.0, 1.0, 1.0), ior))
    V, F, N = quad(center=(0, 0, 0.02), size=3.6)
    parts = [(V, F, N, 0), (*box((-2, -2, 0), (2, 2, 1.6)), 1)]
    return assemble(parts, cam, EnvironmentData(image=_soft_sky()), mats)


def scene_rough_metal(width=24, height=18, roughness=0.4):
    """A GGX (GLOSSY) sphere on a diffuse ground beside a diffuse box, under a
    soft sky: glossy vertices seen directly, via the ground and seen by it."""
    cam = look_at((0, -4, 1.6), (0, 0, 0.6), fov_deg=40, width=width, height=height)
    mats = materials((DIFFUSE, (0.7, 0.7, 0.7)), (GLOSSY, (0.9, 0.7, 0.5), 1.5, roughness),
                     (DIFFUSE, (0.8, 0.2, 0.2)))
    V, F, N = _ground()
    parts = [(V, F, N, 0), (*uv_sphere((0, 0, 0.7), 0.7, 32, 16), 1),
             (*box((0.9, 0.5, 0), (1.5, 1.1, 0.6)), 2)]
    return assemble(parts, cam, EnvironmentData(image=_soft_sky()), mats)

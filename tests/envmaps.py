"""Procedural environment maps for core tests (arrays, row 0 = top)."""
import numpy as np

from engine.core.environment import ut_to_dir


def sky_with_sun(h=32, w=64, sun_dir=(0.4, 0.3, 0.866), sun_radiance=2000.0, sun_cos=0.995):
    t = (np.arange(h) + 0.5) / h
    u = (np.arange(w) + 0.5) / w
    uu, tt = np.meshgrid(u, t)
    d = ut_to_dir(uu.ravel(), tt.ravel()).reshape(h, w, 3)
    z = d[..., 2]
    sky = np.stack([0.3 + 0.4 * np.clip(z, 0, 1), 0.5 + 0.3 * np.clip(z, 0, 1),
                    0.9 + 0.1 * np.clip(z, 0, 1)], -1) * np.where(z > 0, 1.0, 0.3)[..., None]
    sd = np.asarray(sun_dir, float)
    sd /= np.linalg.norm(sd)
    sun = (d @ sd) > sun_cos
    img = sky.copy()
    img[sun] = sun_radiance * np.array([1.0, 0.9, 0.8])
    return img.astype(np.float32)

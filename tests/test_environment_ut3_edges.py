"""Environment.eval_ut3 at the edges of the lookup square: u = 0 and u
next to 1 wrap to the last / first column, t = 0 and t = 1 clamp to the
first / last row; compared with a float64 bilinear reference written out
here (texel centres at (i + 0.5) / size).  A reference that clamps u
instead of wrapping it is caught."""
import numpy as np
import pytest

from engine.core.environment import Environment
from engine.core.scene_data import EnvironmentData

F32 = np.float32


def _reference(img, u, t, wrap=True):
    h, wd = img.shape[:2]
    x = u.astype(np.float64) * wd - 0.5
    y = t.astype(np.float64) * h - 0.5
    x0 = np.floor(x).astype(int)
    y0 = np.floor(y).astype(int)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    if wrap:
        c0, c1 = x0 % wd, (x0 + 1) % wd
    else:
        c0, c1 = np.clip(x0, 0, wd - 1), np.clip(x0 + 1, 0, wd - 1)
    r0, r1 = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    im = img.astype(np.float64)
    top = im[r0, c0] * (1 - fx) + im[r0, c1] * fx
    bot = im[r1, c0] * (1 - fx) + im[r1, c1] * fx
    return top + (bot - top) * fy


@pytest.mark.parametrize("wrong", [False, True])
def test_eval_ut3_wraps_u_and_clamps_t(wrong):
    rng = np.random.default_rng(4)
    img = rng.random((8, 16, 3), dtype=np.float32) + 0.5
    env = Environment(EnvironmentData(image=img, strength=1.0))
    edge_u = F32([0.0, 1e-7, 0.01, 0.5, 0.99, 1.0 - 2.0 ** -24, 1.0])
    edge_t = F32([0.0, 1e-7, 0.03, 0.5, 0.97, 1.0 - 2.0 ** -24, 1.0])
    uu, tt = np.meshgrid(edge_u, edge_t)
    u = np.concatenate([uu.ravel(), rng.random(2000).astype(F32)])
    t = np.concatenate([tt.ravel(), rng.random(2000).astype(F32)])
    got = env.eval_ut3(u, t).T
    ref = _reference(img, u, t, wrap=not wrong)
    assert np.allclose(got, ref, rtol=1e-5, atol=1e-6) != wrong

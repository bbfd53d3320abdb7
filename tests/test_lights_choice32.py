"""lights._choose32 (the NEE light choice on float32 lanes, by comparisons)
picks exactly the light ``lights._choose`` picks (a search over the float64
cumulative probabilities), at random uniforms and at the float32 values
next to every threshold; the thresholds merely rounded to float32 are caught."""
import numpy as np
import pytest

from engine.core.lights import _choose, _choose32

F32 = np.float32
PROBS = [[0.51490301, 0.48509699], [0.3, 0.3, 0.4], [1.0], [0.2, 0.0, 0.8],
         [1 / 3, 1 / 3, 1 / 3], [0.1, 0.7, 0.2, 0.0], [0.05] * 20]


def _uniforms(probs):
    rng = np.random.default_rng(11)
    c = np.cumsum(probs)
    c32 = (c / c[-1]).astype(F32)
    near = [c32, np.nextafter(c32, F32(2)), np.nextafter(c32, F32(-1))]
    u = np.concatenate([rng.random(20000).astype(F32), *near, F32([0.0, 1.0 - 2.0 ** -24])])
    return u[(u >= 0) & (u < 1)]


@pytest.mark.parametrize("wrong", [False, True])
def test_choose32_is_choose(wrong):
    same = [np.array_equal(_choose(np.array(p), u), _choose32(np.array(p), u, round_up=not wrong))
            for p in PROBS for u in [_uniforms(p)]]
    assert all(same) != wrong          # rounded-to-nearest thresholds differ somewhere

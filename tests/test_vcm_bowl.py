"""VCM's weights against a known answer: inside an open sphere (scenes.scene_bowl).

Inside the bowl every point has the same radiance, known per path depth,
and a merge is exact (the sphere within a ball of radius r about one of its
points has area pi r^2), so VCM must give the answer at any radius: every
strategy is live there (the camera sees the inside: x1 diffuse, NEE through
the opening, light vertices connected to x1 and splatted, merges from x2 on
under the default rule, at x1 too under SmallVCM's), and weights that do not
sum to one show as a bias, in the whole image and per path depth (the
strategy images, merges kept by depth).  PATH and BIDIR (no merging)
confirm the answer.
Checks: K seeds, the image mean against the answer, 4 standard errors
(DESIGN.md sec. 8); each wrong variant is set on one render's tracer.  The
faceted shell (128 x 64) and its polygonal opening put the renders about
0.3 % below the sphere's answer (PATH, BIDIR and VCM alike), about one
standard error here.
"""
import functools

import numpy as np
import pytest

import scenes
from stats import agree, region_means, render_seeds, tracer_attrs, z_scores

K = 8
GRID = (1, 1)                # the whole image: the answer is the same in every pixel
MAX_BOUNCES = 3              # depths 1..4
RADIUS = 0.15                # scene units: the sphere's radius is 1


@functools.lru_cache(maxsize=None)
def bowl():
    return scenes.scene_bowl()


def answer():
    return scenes.bowl_answer(bowl(), range(1, MAX_BOUNCES + 2))


def regions(method, seed, **kw):
    return region_means(render_seeds(bowl(), K=K, method=method, samples=16, seed=seed,
                                     max_bounces=MAX_BOUNCES, **kw), GRID)


@pytest.mark.parametrize("method", ["PATH", "BIDIR"])
def test_the_answer_holds_without_merging(method):
    a = regions(method, seed=3)
    print(f"bowl {method}: mean {a.mean():.5f} against {answer():.5f}, "
          f"max z {z_scores(a, answer()).max():.1f}")
    assert agree(a, answer())


@pytest.mark.parametrize("rule", [{}, dict(merge_at_primary=True)], ids=["default", "merge_at_x1"])
def test_vcm_gives_the_answer_under_both_rules(rule):
    a = regions("VCM", seed=3, vcm_radius=RADIUS, prepare=tracer_attrs(**rule) if rule else None)
    print(f"bowl VCM {rule}: mean {a.mean():.5f} against {answer():.5f}, "
          f"max z {z_scores(a, answer()).max():.1f}")
    assert agree(a, answer())


@pytest.mark.parametrize("attrs", [dict(merge_weighted=False), dict(primary_in_weights=True),
                                   dict(kernel_area_scale=1.25)],
                         ids=["unweighted_merges", "x1_merges_in_weights", "kernel_area_x1.25"])
def test_the_answer_rejects_wrong_weights(attrs):
    """Measured (same seeds): unweighted merges +86 % (z 67), x1 merges left
    in the weights -26 % (z -113), merges normalized by 1.25 pi r^2 -4.6 %
    (z -17)."""
    a = regions("VCM", seed=3, vcm_radius=RADIUS, prepare=tracer_attrs(**attrs))
    print(f"bowl VCM {attrs}: mean {a.mean():.5f} against {answer():.5f}, "
          f"max z {z_scores(a, answer()).max():.1f}")
    assert not agree(a, answer())


# --- per depth: the strategies of each depth, merges included, sum to its answer ------
def _by_depth(r):
    """(MAX_BOUNCES + 1, H, W, 3): per depth k = 1 .. 4 (surface vertices) the
    sum of the strategy images (s, t) with s + t - 2 = k and the merges of
    depth k."""
    out = np.zeros((MAX_BOUNCES + 1,) + r.image.shape)
    for key, img in r.strategies.items():
        if key == "rest" or key == ("merge", "rest"):
            assert not img.any()                # nothing deeper than max_bounces + 1
            continue
        k = key[1] if key[0] == "merge" else key[0] + key[1] - 2
        if k >= 1:
            out[k - 1] += img
    return out


def depth_means(seed=5, **attrs):
    """(K, depths) image means per depth."""
    from engine.core.renderer import render
    from engine.core.settings import RenderSettings
    out = []
    for k in range(K):
        r = render(bowl(), RenderSettings(method="VCM", samples=16, seed=seed * 1000 + k,
                                          max_bounces=MAX_BOUNCES, vcm_radius=RADIUS,
                                          bidir_strategy_images=True),
                   prepare=tracer_attrs(**attrs) if attrs else None)
        out.append(_by_depth(r).mean(axis=(1, 2, 3)))
    return np.array(out)


def depth_answers():
    return np.array([scenes.bowl_answer(bowl(), [k]) for k in range(1, MAX_BOUNCES + 2)])


def test_each_depth_sums_to_its_answer():
    """For each depth k = 1..4 VCM's weighted strategies of depth k (the
    connections and splats of every (s, t), NEE, the camera path reaching the
    sky, and the merges) sum to rho f (rho (1 - f))^(k - 1)."""
    a = depth_means()
    print(f"bowl VCM per depth: {np.round(a.mean(0), 5)} against {np.round(depth_answers(), 5)}, "
          f"z {np.round(z_scores(a, depth_answers()), 1)}")
    assert agree(a, depth_answers())


@pytest.mark.parametrize("term", ["splat", "nee", "connect", "update_dvc", "update_dvm"])
def test_each_x1_term_left_in_the_weights_fails_a_depth(term):
    """Each of the five weights that leave out the skipped merges at x1,
    left counting them on its own (``primary_kept_in``), fails the depth
    check: the t = 1 splats (depth >= 1), NEE and connections from x1, the
    camera's update x1 -> x2 of dVC and of dVM (depth >= 2).  Measured max
    z (correct: 2.1): splat 5.8, NEE 16.7, connections 6.1, dVC update 58,
    dVM update 12."""
    a = depth_means(primary_kept_in=(term,))
    z = z_scores(a, depth_answers())
    print(f"bowl VCM, x1 merges kept in '{term}': per depth {np.round(a.mean(0), 5)}, z {np.round(z, 1)}")
    assert not agree(a, depth_answers())

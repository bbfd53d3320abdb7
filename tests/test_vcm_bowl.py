"""VCM's weights against a known answer: inside an open sphere (scenes.scene_bowl).

Inside the bowl every point has the same radiance, known per path depth,
and a merge is exact (the sphere within a ball of radius r about one of its
points has area pi r^2), so VCM must give the answer at any radius: every
strategy is live there (the camera sees the inside: x1 diffuse, NEE through
the opening, light vertices connected to x1 and splatted, merges from x2 on
under the default rule, at x1 too under SmallVCM's), and weights that do not
sum to one show as a bias.  PATH and BIDIR (no merging) confirm the answer.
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
from stats import agree, region_means, render_seeds, z_scores

K = 8
GRID = (1, 1)                # the whole image: the answer is the same in every pixel
MAX_BOUNCES = 3              # depths 1..4
RADIUS = 0.15                # scene units: the sphere's radius is 1


def _set(**attrs):
    def prepare(ctx, tracer):
        for k, v in attrs.items():
            setattr(tracer, k, v)
    return prepare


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
    a = regions("VCM", seed=3, vcm_radius=RADIUS, prepare=_set(**rule) if rule else None)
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
    a = regions("VCM", seed=3, vcm_radius=RADIUS, prepare=_set(**attrs))
    print(f"bowl VCM {attrs}: mean {a.mean():.5f} against {answer():.5f}, "
          f"max z {z_scores(a, answer()).max():.1f}")
    assert not agree(a, answer())

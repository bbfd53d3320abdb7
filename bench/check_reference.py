"""How far a committed reference is from long renders of other methods, by pixels.

    .venv/bin/python bench/check_reference.py [--seconds 60] [--methods BIDIR,PATH]
        [--also FILE.exr] scene ...

Per scene, at the chart's 80x60 against the committed reference averaged down
2x (as the chart and ``bench_equal_time`` compare): every method renders two
halves of ``--seconds`` each (seeds 901 and 902, worker processes), and the
script prints, split into the pixels that see the floor or sky directly and
those that see glass or a mirror first (``metrics.direct_view``; the parts
add up to the relMSE over all pixels, the reference's denominators):

- half against half: twice one half's own error, so the mean of the two
  halves carries about a quarter of it;
- the mean of the halves against the reference;
- the means of every two methods against each other;
- with ``--also``, the means against another 160x120 reference of the
  scene too (an earlier one: ``git show <commit>:bench/references/<scene>.exr``).

Two unbiased methods whose means agree with each other to their own noise
but not with the reference say that the reference is off there (the caustic
scene's LIGHT reference behind its glass ball, 2026-12-16).
"""
import argparse
import os
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench import metrics  # noqa: E402
from bench.bench_equal_time import method_settings, reference  # noqa: E402
from engine.core.renderer import render  # noqa: E402
from engine.core.settings import RenderSettings  # noqa: E402


def split_relmse(a, b, den, through):
    """(direct, through glass) parts of mean((a - b)^2 / den)."""
    e = ((a - b) ** 2 / den).mean(axis=2)
    return e[~through].sum() / e.size, e[through].sum() / e.size


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--methods", default="BIDIR,PATH")
    ap.add_argument("--also", action="append", default=[], metavar="FILE",
                    help="another 160x120 reference of the (one) scene to compare with "
                         "(repeatable)")
    a = ap.parse_args(argv)
    from engine.core.exr_io import read_exr
    fmt = "direct {:.3g} | through glass {:.3g}"
    for name in a.scenes:
        ref, sd = reference(name)
        ref = ref[..., :3].astype(np.float64)
        through = ~metrics.direct_view(sd)
        den = ref ** 2 + metrics.REL_EPS
        means = {}
        for label in a.methods.split(","):
            halves = []
            for seed in (901, 902):
                r = render(sd, RenderSettings(samples=10 ** 6, time_limit=a.seconds, seed=seed,
                                              **method_settings(label)))
                halves.append(np.asarray(r.image, np.float64)[..., :3])
            means[label] = 0.5 * (halves[0] + halves[1])
            print(f"{name}: {label} ({r.passes} passes a half) half vs half "
                  + fmt.format(*split_relmse(halves[0], halves[1], den, through))
                  + "; mean vs reference "
                  + fmt.format(*split_relmse(means[label], ref, den, through)), flush=True)
        for path in a.also:
            other = metrics.downsample(read_exr(path), 2)[..., :3].astype(np.float64)
            print(f"{name}: {os.path.basename(path)} vs reference "
                  + fmt.format(*split_relmse(other, ref, den, through)))
            for label, m in means.items():
                print(f"{name}: {label} mean vs {os.path.basename(path)} "
                      + fmt.format(*split_relmse(m, other, den, through)))
        labels = list(means)
        for i, x in enumerate(labels):
            for y in labels[i + 1:]:
                print(f"{name}: {x} mean vs {y} mean "
                      + fmt.format(*split_relmse(means[x], means[y], den, through)))


if __name__ == "__main__":
    main()

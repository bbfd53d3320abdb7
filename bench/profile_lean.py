"""Profile of one tree's batches (issue 11): cProfile of a one-thread render
(no worker processes) of bench_lean's ``then`` or ``now`` scene, the top
functions by their own time, and Embree's share of the batch time.

    .venv/bin/python bench/profile_lean.py --base /work/wt-base [--method LIGHT]
        [--scene then] [--samples 4] [--top 30] [--sort tottime] [--full]
"""
import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import pstats  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import bench_lean  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="checkout of c650de5 (for its 'then' scene)")
    ap.add_argument("--tree", default=bench_lean.REPO, help="the tree to profile (default: this one)")
    ap.add_argument("--method", default="LIGHT")
    ap.add_argument("--scene", default="then", help="then, now or plain (bench_workers' scene)")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--sort", default="tottime")
    ap.add_argument("--callers", default=None,
                    help="also print the callers of the functions matching this pattern "
                         "(e.g. take)")
    ap.add_argument("--callees", default=None,
                    help="also print the callees of the functions matching this pattern")
    ap.add_argument("--full", action="store_true",
                    help="profile a whole render (one thread, no workers: BIDIR's pilot, "
                         "its c and K, every pass's batches) instead of --samples passes "
                         "of batches at c = 1")
    args = ap.parse_args()
    W, H = (int(v) for v in args.size.split("x"))
    tree = bench_lean.load_tree(args.tree, "prof_tree")
    if args.scene == "plain":
        # the default scene as bench_workers renders it beside the base
        # (bench_workers.base_compatible: no sun, no texture, GGX as mirror)
        import bench_workers
        data, _ = bench_workers.base_compatible(bench_lean.default_scene(W, H),
                                                tree["scene_data"])
    else:
        data = bench_lean.scenes(os.path.abspath(args.base), W, H)[args.scene]
        data = bench_lean.convert(data, tree["scene_data"])
    S, R = tree["settings"], tree["renderer"]
    got = {}
    s = S.RenderSettings(method=args.method, samples=1, threads=1, seed=0)
    R.render(data, s, processes=False, prepare=lambda ctx, tr: got.update(ctx=ctx, tracer=tr))
    ctx, tracer = got["ctx"], got["tracer"]
    npix = ctx.camera.num_pixels
    size = R.batch_size(npix)
    batches = [np.arange(a, min(a + size, npix)) for a in range(0, npix, size)]
    run_batch = R._run_batch
    e0 = ctx.accel.embree_seconds
    pr = cProfile.Profile()
    if args.full:
        # the batches run on the render's thread: the profiler on inside each
        tree["cpu"][0] = 0.0

        def profiled(*a, **k):
            pr.enable()
            try:
                return run_batch(*a, **k)
            finally:
                pr.disable()

        R._run_batch = profiled
        try:
            r = R.render(data, S.RenderSettings(method=args.method, samples=args.samples,
                                                threads=1, seed=0), processes=False)
        finally:
            R._run_batch = run_batch
        st = r.stats
        print(f"{args.method} {args.scene} {W}x{H} {args.samples} spp, a whole render, "
              f"batches of {st['batch_pixels']}, c = {st.get('bidir_light_fraction')}, "
              f"K = {st.get('bidir_camera_samples')}: Embree {st['embree_share']:.1%} of "
              f"the batches' time under the profiler; load {os.getloadavg()[0]:.2f}")
    else:
        c0 = time.thread_time()
        pr.enable()
        for k in range(1, args.samples + 1):
            for b, pix in enumerate(batches):
                run_batch(ctx, tracer, k, b, pix)
        pr.disable()
        cpu = time.thread_time() - c0
        emb = ctx.accel.embree_seconds - e0
        print(f"{args.method} {args.scene} {W}x{H} {args.samples} spp, batches of {size}: "
              f"{args.samples * npix / cpu:.0f} samples per CPU-s under the profiler, Embree "
              f"{emb:.3f} s of {cpu:.3f} s CPU; load {os.getloadavg()[0]:.2f}")
    st = pstats.Stats(pr).strip_dirs().sort_stats(args.sort)
    st.print_stats(args.top)
    if args.callers:
        st.print_callers(args.callers)
    if args.callees:
        st.print_callees(args.callees)


if __name__ == "__main__":
    main()

"""Entry of a render worker process (run by ``runpy.run_path``; see workers.py).

Runs in a plain Python (Blender's bundled one inside Blender): loads the
``engine`` folder as the top-level package ``planelight_core`` (never bpy),
receives the geometry once, then answers render and job messages.  The
globals CONN, ENGINE_DIR, CONTROL and WORKERS are set by the parent.
"""
import os
import sys
import time

_t_started = time.perf_counter()
for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")


def _load_core(engine_dir):
    import importlib.util
    name = "planelight_core"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(
        name, os.path.join(engine_dir, "__init__.py"), submodule_search_locations=[engine_dir])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _numpy_hugepage():
    """Whether this process's numpy advises huge pages for its large arrays
    (workers.py starts workers with NUMPY_MADVISE_HUGEPAGE=0); None where
    numpy does not say (a private query, for the setup report only)."""
    import numpy as np
    for name in ("numpy._core.multiarray", "numpy.core.multiarray"):
        try:
            mod = __import__(name, fromlist=["_get_madvise_hugepage"])
            return bool(mod._get_madvise_hugepage())
        except (ImportError, AttributeError):
            continue
    return None


def _rss() -> int:
    """Resident memory of this process now, in bytes (Linux), else its peak."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        try:
            import resource
            return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        except Exception:
            return 0


def _main(conn, engine_dir, control_name, workers):
    import importlib
    import traceback
    _load_core(engine_dir)
    core = lambda m: importlib.import_module("planelight_core." + m)    # noqa: E731
    from multiprocessing import shared_memory
    W = core("workers")
    sd = core("scene_data")
    accel_mod = core("accel")
    renderer = core("renderer")
    context = core("context")
    settings_mod = core("settings")
    sampler_mod = core("sampler")

    control = shared_memory.SharedMemory(name=control_name)
    conn.send(("ready", {"pid": os.getpid(), "import": time.perf_counter() - _t_started,
                         "cpu": time.process_time(),            # interpreter start + imports
                         "bpy_loaded": "bpy" in sys.modules,
                         "numpy_hugepage": _numpy_hugepage(),
                         "malloc_top_pad": os.environ.get("MALLOC_TOP_PAD_")}))
    arrays, accel = None, None

    def load(geo_name, layout):
        c0 = time.process_time()
        t0 = time.perf_counter()
        geo = shared_memory.SharedMemory(name=geo_name)
        try:
            arrays = dict(zip(W.GEOMETRY, W.unpack_arrays(layout, geo.buf, copy=True)))
        finally:
            geo.close()
        t_geo = time.perf_counter() - t0
        placeholder = sd.SceneData(object_names=[], materials=sd.Materials.default_gray(),
                                   camera=None, environment=sd.EnvironmentData(), **arrays)
        t0 = time.perf_counter()
        accel = accel_mod.Accel(placeholder)
        accel.commit()                  # the lazy first build holds the GIL: do it now
        t_bvh = time.perf_counter() - t0
        return arrays, accel, {"pid": os.getpid(), "geometry": t_geo, "bvh": t_bvh,
                               "cpu": time.process_time() - c0,
                               "rss": _rss(), "bpy_loaded": "bpy" in sys.modules}

    def cancel():
        return control.buf[0] != 0

    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            break
        if msg[0] == "quit":
            break
        if msg[0] == "geometry":
            arrays = accel = None
            try:
                arrays, accel, info = load(msg[1], msg[2])
                conn.send(("loaded", info))
            except Exception:
                conn.send(("error", traceback.format_exc()))
            continue
        if msg[0] != "render":
            continue
        _, rest, settings_d, sampler_kind, slot_names, world_name, world_layout = msg
        c_render = time.process_time()
        slots = []
        try:
            slots = [shared_memory.SharedMemory(name=n) for n in slot_names]
            world = shared_memory.SharedMemory(name=world_name)
            try:                        # the world's image and the textures' texels, copied
                W.attach_arrays(rest, W.unpack_arrays(world_layout, world.buf, copy=True))
            finally:
                world.close()
            scene = sd.SceneData(
                object_names=rest["object_names"], materials=sd.Materials(**rest["materials"]),
                camera=sd.CameraData(**rest["camera"]),
                environment=sd.EnvironmentData(**rest["environment"]),
                warnings=rest["warnings"], uvs=rest["uvs"],
                textures=[core("texture").TextureData(**t) for t in rest["textures"]],
                suns=[core("lights").SunData(**sun) for sun in rest["suns"]], **arrays)
            settings = settings_mod.RenderSettings(**settings_d)
            accel.set_uvs(scene.uvs, len(scene.triangles))      # the BVH is kept, the UVs are not
            ctx = context.RenderContext(scene, settings, cancel, accel=accel)
            ctx.sampler = sampler_mod.make_sampler(sampler_kind, ctx.settings.seed)
            tracer = renderer.make_tracer(ctx)
            # the parent builds no context of its own: worker 0's warnings are the render's
            conn.send(("ready", {"warnings": list(ctx.warnings)}))
        except context.Cancelled:
            conn.send(("cancelled",))
            ctx = None
        except Exception:
            conn.send(("error", traceback.format_exc()))
            ctx = None
        while True:
            try:
                m = conn.recv()
            except (EOFError, OSError):
                m = ("quit",)
            if m[0] != "job":
                break
            if ctx is None:
                continue
            job, s, recs = m[1], m[2], m[3]
            for kind, small in recs or ():      # worker 0: earlier jobs' statistics, in job order
                renderer.record_remote(tracer, kind, small)
            # the time limit is over: queued jobs are skipped (the parent's flag;
            # whole passes: also this worker's own look at the deadline, since
            # it takes a queued job before the parent has read the last one)
            if control.buf[1] != 0 or (job[0] > 0 and time.perf_counter() >= W.deadline(control.buf)):
                conn.send(("skipped",))
                continue
            r0, e0, c0 = accel.rays, accel.embree_seconds, time.process_time()
            try:
                # a batch, or (VCM) a whole pass: its photons, then its batches
                (radiance, light), dt = renderer._run_job(ctx, tracer, job)
            except context.Cancelled:
                conn.send(("cancelled",))
                continue
            except Exception:
                conn.send(("error", traceback.format_exc()))
                continue
            enc, big = W.encode_result(light, radiance)
            if W.packed_size(big) <= slots[s].size:
                lay = W.pack_arrays(big, slots[s].buf)
            else:                       # too large for the slot: through the pipe
                lay = None
                enc = (enc, big)
            conn.send(("done", lay, enc, dt,
                       {"rays": accel.rays - r0, "embree": accel.embree_seconds - e0,
                        "cpu": time.process_time() - c0}))
        for b in slots:
            b.close()
        if m[0] == "end":
            report = None
            if m[1] is not None and ctx is not None:     # worker 0: the tracer's statistics
                for kind, small in m[1]:
                    renderer.record_remote(tracer, kind, small)
                report = {"tracer_summary": tracer.summary() if tracer is not None else None,
                          "tracer_warnings": tracer.warnings() if tracer is not None else []}
            conn.send(("ended", time.process_time() - c_render, report))
        if m[0] == "quit":
            break
    control.close()


if __name__ == "__planelight_worker__":
    _main(CONN, ENGINE_DIR, CONTROL, WORKERS)     # noqa: F821

"""Persistent render worker processes (DESIGN.md sec. 13), parent side.

A ``WorkerPool`` holds N spawn-context processes.  Each one runs
``worker_main.py`` (started through ``runpy.run_path``, so the child never has
to import the extension's ``bl_ext...`` package), which loads this ``engine``
folder as the top-level package ``planelight_core`` and never imports bpy.

Protocol, one ``Pipe`` per worker (no queues, no ``Pool``):
- at start: the geometry arrays (vertices, triangles, normals, material,
  object_id) through one shared-memory block; the worker copies them, builds
  its Embree scene, traces one ray and answers ``ready``; the block is then
  unlinked.  Workers stay alive across renders while the geometry's
  fingerprint does not change.
- per render: the rest of the scene and the settings as plain dicts (the
  core's classes live under different module names in the two processes),
  and the names of this render's result slots (shared memory).
- per render, the answer: ``ready`` with the context's warnings (the parent
  builds no context of its own: no second BVH, no tracer).
- per job: (pass, batch, pixel range, slot, records); the worker runs the
  renderer's own ``_run_job`` (a batch; for VCM a whole pass: its photons,
  then its camera batches in the render's fixed split) and writes the
  result's arrays into the slot (each once); the small rest of the result
  comes back through the pipe.
  The parent sums films in job order, so the image does not depend on the
  worker count, and forwards those small fields ("records"), in job order,
  to worker 0, whose tracer keeps the render's statistics; ``end`` carries
  the last records, and worker 0's ``ended`` the tracer's summary and
  warnings (every worker's: its CPU seconds).
- cancel: a one-byte shared flag the workers' ``ctx.check_cancel`` reads;
  the parent polls Esc while the workers start, build and set up, too.  A
  second byte (whole-pass jobs, once the time limit is over) makes workers
  answer ``skipped`` to the jobs they have not started; the parent then
  consumes no later job (job order).

The parent holds and unlinks every block (``finally``); workers end on
``shutdown()`` (``unregister``, atexit) or when their pipe closes.
"""
from __future__ import annotations

import atexit
import hashlib
import math
import os
import struct
import sys
import threading
import time
from dataclasses import asdict, fields, is_dataclass

import numpy as np

GEOMETRY = ("vertices", "triangles", "normals", "material", "object_id")
START_TIMEOUT = 600.0        # seconds for a worker to copy the geometry and build its BVH


class WorkerStartError(RuntimeError):
    """Worker processes could not be started; the render falls back to threads."""


# glibc's M_TOP_PAD for the workers (bytes): free heap memory kept for the
# next batch instead of returned to the system (see WorkerPool._start)
WORKER_TOP_PAD = 128 << 20


def geometry_key(scene) -> str:
    h = hashlib.blake2b(digest_size=16)
    for name in GEOMETRY:
        a = np.ascontiguousarray(getattr(scene, name))
        h.update(f"{name}{a.dtype.str}{a.shape}".encode())
        if a.size:
            h.update(a.reshape(-1).view(np.uint8))
    return h.hexdigest()


def _plain(obj) -> dict:
    """A flat dataclass's fields as a dict of the same objects (``asdict``
    would deep-copy every array: a 4k world map per worker and render)."""
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


def scene_rest(scene) -> tuple:
    """The non-geometry part of a SceneData as plain Python/numpy values,
    and its large arrays apart: ``(rest, arrays)``.  The world's image and
    the textures' texels are None in ``rest``; ``arrays`` holds them (the
    image first, an empty array where there is none), to travel once
    through a shared-memory block, not pickled once per worker
    (``attach_arrays`` puts them back)."""
    env = _plain(scene.environment)
    image = env["image"]
    env["image"] = None
    textures = [_plain(t) for t in scene.textures]
    arrays = [np.zeros((0, 0, 3), np.float32) if image is None else image]
    for t in textures:
        arrays.append(t["texels"])
        t["texels"] = None
    rest = {
        "object_names": list(scene.object_names),
        "materials": _plain(scene.materials),
        "camera": _plain(scene.camera),
        "environment": env,
        "has_image": image is not None,
        "warnings": list(scene.warnings),
        # per-corner UVs and Sun lamps (pickled with the render message)
        "uvs": scene.uvs,
        "textures": textures,
        "suns": [_plain(sun) for sun in scene.suns],
    }
    return rest, arrays


def attach_arrays(rest, arrays):
    """``scene_rest``'s large arrays back into ``rest`` (in place)."""
    rest["environment"]["image"] = arrays[0] if rest.pop("has_image") else None
    for t, a in zip(rest["textures"], arrays[1:]):
        t["texels"] = a
    return rest


def pack_arrays(arrays, buf):
    """Copy arrays into a bytes buffer one after another: [(offset, dtype, shape)]."""
    out, off = [], 0
    for a in arrays:
        a = np.ascontiguousarray(a)
        n = a.nbytes
        if n:
            np.frombuffer(buf, np.uint8, n, off)[:] = a.reshape(-1).view(np.uint8)
        out.append((off, a.dtype.str, a.shape))
        off += (n + 63) // 64 * 64
    return out


def unpack_arrays(layout, buf, copy=True):
    res = []
    for off, dt, shape in layout:
        dt = np.dtype(dt)
        n = int(np.prod(shape, dtype=np.int64))
        a = np.frombuffer(buf, dt, n, off).reshape(shape) if n else np.zeros(shape, dt)
        res.append(a.copy() if copy else a)
    return res


def packed_size(arrays) -> int:
    return sum((np.asarray(a).nbytes + 63) // 64 * 64 for a in arrays) + 64


def encode_result(obj, radiance):
    """A batch result split for the other process: ((kind, small fields, [(field,
    index)]), arrays), arrays[0] = ``radiance``.  The arrays go into a shared
    slot, each once (a field that is the radiance itself points at index 0);
    the small fields go through the pipe, and the parent forwards them to
    worker 0's tracer (its statistics)."""
    arrays = [radiance]
    if obj is None:
        return None, arrays
    if not is_dataclass(obj):
        raise TypeError(f"cannot send a {type(obj).__name__} between processes")
    small, named = {}, []
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            if v is radiance:
                named.append((f.name, 0))
            else:
                named.append((f.name, len(arrays)))
                arrays.append(v)
        else:
            small[f.name] = v
    return (type(obj).__name__, small, named), arrays


CREATED = []             # names of every block this process made (tests check they are gone)


class _Shm:
    @staticmethod
    def SharedMemory(create=True, size=64):
        from multiprocessing import shared_memory
        b = shared_memory.SharedMemory(create=True, size=size)
        CREATED.append(b.name.lstrip("/"))
        return b


def _shm():
    return _Shm


class WorkerPool:
    def __init__(self, scene, count: int, executable=None, cancel=None):
        self.count = int(count)
        self.key = None
        self.procs, self.conns = [], []
        self.setup = []                 # per worker: start / geometry / bvh seconds, memory
        self.closed = False
        self.last_cpu = 0.0             # the workers' CPU seconds in the last render
        self.last_report = {}           # worker 0's context warnings and tracer statistics
        self.last_tail = 0.0            # the workers' idle seconds at the last render's end
        self.last_guessed = [0, 0]      # the last render's jobs run on a guess: kept, dropped
        self.unclaimed_cpu = 0.0        # workers' CPU in start and geometry loads, not yet
                                        # counted by a render (claim_setup_cpu)
        self._lock = threading.Lock()   # one render at a time uses the pool
        shm = _shm()
        self.control = shm.SharedMemory(create=True, size=64)
        self.control.buf[0] = 0
        try:
            self._start(executable, cancel)
            self.load(scene, cancel)
        except BaseException:
            self.close(wait=False)
            raise

    def load(self, scene, cancel=None):
        """Hand the geometry to every worker once (each builds its own Embree scene).

        ``cancel()`` is polled while they build; if it turns true, Cancelled is
        raised and the pool must be closed (its workers are mid-build)."""
        key = geometry_key(scene)
        if key == self.key:
            return
        self.key = None
        arrays = [getattr(scene, n) for n in GEOMETRY]
        geo = _shm().SharedMemory(create=True, size=packed_size(arrays))
        try:
            layout = pack_arrays(arrays, geo.buf)
            t0 = time.perf_counter()
            for c in self.conns:
                c.send(("geometry", geo.name, layout))
            setup = []
            for p, c, st in zip(self.procs, self.conns, self.started):
                msg = self._recv(c, p, START_TIMEOUT, cancel)
                if msg[0] != "loaded":
                    raise WorkerStartError(f"a worker could not load the geometry:\n{msg[1]}")
                d = dict(msg[1], start=st, handover=time.perf_counter() - t0)
                self.unclaimed_cpu += d.pop("cpu", 0.0)
                setup.append(d)
            self.setup = setup
            self.key = key
        finally:
            geo.close()
            geo.unlink()

    def _start(self, executable, cancel=None):
        import multiprocessing as mp
        from multiprocessing import spawn
        import runpy
        exe = executable or spawn.get_executable()
        if not exe or not os.path.exists(exe) or not os.access(exe, os.X_OK):
            raise WorkerStartError(f"no Python executable to start workers with ({exe!r})")
        ctx = mp.get_context("spawn")
        entry = os.path.join(os.path.dirname(os.path.abspath(__file__)), "worker_main.py")
        engine_dir = os.path.dirname(entry)
        main = sys.modules.get("__main__")
        saved = {k: main.__dict__[k] for k in ("__file__", "__spec__") if main and k in main.__dict__}
        blas = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
        env_saved = {k: os.environ.get(k) for k in blas + ("NUMPY_MADVISE_HUGEPAGE",
                                                            "MALLOC_TOP_PAD_")}
        old_exe = spawn.get_executable()
        t0 = time.perf_counter()
        try:
            # spawn re-runs __main__ in the child (a Blender script, pytest): not wanted
            if main is not None:
                main.__dict__.pop("__file__", None)
                main.__dict__["__spec__"] = None
            for k in blas:
                os.environ[k] = "1"
            if env_saved["NUMPY_MADVISE_HUGEPAGE"] is None:
                # numpy advises transparent huge pages for every array of
                # 4 MiB or more.  On a virtual machine whose balloon reports
                # free memory to the host (as here), a huge page's first
                # fault can be a host fault: a fresh 64 MiB array took up
                # to 0.6-0.8 s with the advice (1-11 in 40), never over
                # 0.03 s without.  That is a big scene's setup (1M
                # triangles, 2 workers: 4.2 against 1.7 s) and a cold
                # render's tables.  Warm renders on 2 workers were as
                # fast or faster; on 1 worker PATH lost 7 % of its TLB
                # reach (bench/bench_hugepage.py).  A value the user set is
                # kept.
                os.environ["NUMPY_MADVISE_HUGEPAGE"] = "0"
            if not any(k.startswith("MALLOC_") or k == "GLIBC_TUNABLES" for k in os.environ):
                # glibc returns the free top of the heap to the system once it
                # passes its trim threshold (dynamic, at most 64 MiB), and the
                # next batch faults the pages in again: LIGHT's batches at
                # 320x240 did so with 13-32 MB each (3-8k minor faults, 7 % of
                # their CPU time).  A top pad keeps that much free memory in
                # the heap (bench/bench_malloc.py).  Leaves the dynamic mmap
                # threshold alone (MALLOC_TRIM_THRESHOLD_ would fix it at
                # 128 kB); any malloc setting of the user's is kept.
                os.environ["MALLOC_TOP_PAD_"] = str(WORKER_TOP_PAD)
            if executable:
                spawn.set_executable(executable)
            for i in range(self.count):
                parent, child = ctx.Pipe()
                p = ctx.Process(target=runpy.run_path, args=(entry,), daemon=True,
                                name=f"planelight-worker-{i}",
                                kwargs={"run_name": "__planelight_worker__",
                                        "init_globals": {"CONN": child, "ENGINE_DIR": engine_dir,
                                                         "CONTROL": self.control.name,
                                                         "WORKERS": self.count}})
                p.start()
                child.close()
                self.procs.append(p)
                self.conns.append(parent)
        except Exception as err:
            raise WorkerStartError(f"{type(err).__name__}: {err}") from err
        finally:
            if executable:
                spawn.set_executable(old_exe)
            for k, v in env_saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            if main is not None:
                main.__dict__.update(saved)
                if "__spec__" not in saved:
                    main.__dict__.pop("__spec__", None)
        self.started = []
        for p, c in zip(self.procs, self.conns):
            msg = self._recv(c, p, START_TIMEOUT, cancel)
            if msg[0] != "ready":
                raise WorkerStartError(f"a worker failed to start: {msg[1]}")
            self.started.append(time.perf_counter() - t0)
            self.unclaimed_cpu += msg[1].get("cpu", 0.0)
            self.info = msg[1]

    @staticmethod
    def _recv(conn, proc, timeout, cancel=None):
        t_end = time.monotonic() + timeout
        while not conn.poll(0.05):
            if cancel is not None and cancel():
                from .context import Cancelled
                raise Cancelled()
            if not proc.is_alive():
                raise WorkerStartError(f"worker {proc.name} exited with code {proc.exitcode}")
            if time.monotonic() > t_end:
                raise WorkerStartError(f"worker {proc.name} did not answer in {timeout:.0f} s")
        try:
            return conn.recv()
        except (EOFError, OSError) as err:
            raise WorkerStartError(f"worker {proc.name} closed its pipe ({err})") from err

    def claim_setup_cpu(self) -> float:
        """The workers' CPU seconds in starting and loading geometry since the last
        claim: the render that made the pool start or load pays them, once."""
        cpu, self.unclaimed_cpu = self.unclaimed_cpu, 0.0
        return cpu

    def blocks_held(self) -> list:
        """Names of the shared-memory blocks this pool holds between renders."""
        return [] if self.closed else [self.control.name.lstrip("/")]

    def alive(self) -> bool:
        return not self.closed and all(p.is_alive() for p in self.procs)

    def close(self, wait=True):
        """End the workers: ask them to quit (``wait``: up to 5 s each), then terminate."""
        if self.closed:
            return
        self.closed = True
        for c in self.conns:
            try:
                c.send(("quit",))
            except (OSError, ValueError):
                pass
        for p in self.procs:
            p.join(5 if wait else 0.2)
            if p.is_alive():
                p.terminate()
                p.join(5)
        for c in self.conns:
            c.close()
        for p in self.procs:
            try:
                p.close()
            except ValueError:
                pass
        try:
            self.control.close()
            self.control.unlink()
        except FileNotFoundError:
            pass

    # -- one render ------------------------------------------------------------------
    def run(self, scene, settings, sampler_kind, jobs, slot_bytes, consume, cancelled,
            on_cancel, on_ready=None, skip_queued=False, time_limit=0.0):
        """Run ``jobs`` [(pass, batch, start, stop)] in order; ``consume(job, arrays,
        encoded, dt, stats)`` is called in job order.  ``cancelled()`` polled while
        waiting (while the workers set the render up, too: then Cancelled is
        raised); ``on_ready()`` once every worker has built its context for
        this render.  ``skip_queued``: once ``consume`` asks to stop (the time
        limit), the jobs a worker has not started yet are skipped, not run
        (whole-pass jobs, VCM: a queued pass can take seconds); without it the
        jobs in flight all finish (batches: a fraction of a second each).
        ``time_limit`` > 0 (with ``skip_queued``): the workers also skip, by
        themselves, every job after the first that they would start once
        ``time_limit`` seconds of ``time.perf_counter`` (one clock for all
        processes) have passed since ``on_ready``: a worker takes its queued
        job as soon as it has sent the last one, before the parent has read
        that result and could raise the flag.
        Returns True if the render was cancelled inside a worker.
        Afterwards ``last_cpu`` holds the workers' CPU seconds and
        ``last_report`` worker 0's context warnings and tracer statistics."""
        shm = _shm()
        slots_per_worker = 2
        blocks = []
        self._records = []              # small job fields not yet sent to worker 0
        with self._lock:
            self.control.buf[0] = 0
            self.control.buf[1] = 0
            set_deadline(self.control.buf, math.inf)
            self.last_report = {}
            try:
                for _ in range(self.count * slots_per_worker):
                    blocks.append(shm.SharedMemory(create=True, size=max(slot_bytes, 64)))
                rest, big = scene_rest(scene)
                world = shm.SharedMemory(create=True, size=packed_size(big))
                blocks.append(world)
                layout = pack_arrays(big, world.buf)
                for w, c in enumerate(self.conns):
                    c.send(("render", rest, asdict(settings), sampler_kind,
                            [b.name for b in blocks[w * slots_per_worker:(w + 1) * slots_per_worker]],
                            world.name, layout))
                for w, (c, p) in enumerate(zip(self.conns, self.procs)):
                    try:
                        msg = self._recv(c, p, START_TIMEOUT, cancelled)
                    except BaseException:
                        self.control.buf[0] = 1          # the others stop setting up
                        raise
                    if msg[0] == "cancelled":
                        from .context import Cancelled
                        raise Cancelled()
                    if msg[0] != "ready":
                        raise RuntimeError(f"worker {w} could not set up the render:\n{msg[1]}")
                    if w == 0:
                        self.last_report["context_warnings"] = msg[1]["warnings"]
                # every worker has copied the world's arrays out: free the block now
                # (a 4k map is 100 MB of /dev/shm)
                blocks.remove(world)
                world.close()
                world.unlink()
                if on_ready is not None:
                    on_ready()          # the render's clock starts when every worker is set up
                if skip_queued and time_limit > 0:
                    set_deadline(self.control.buf, time.perf_counter() + time_limit)
                return self._loop(jobs, blocks, slots_per_worker, consume, cancelled, on_cancel,
                                  skip_queued)
            finally:
                for w, c in enumerate(self.conns):
                    try:
                        c.send(("end", self._records if w == 0 else None))
                    except (OSError, ValueError):
                        pass
                self._records = []
                self.last_cpu = 0.0     # the workers' CPU seconds in this render (setup + jobs)
                for w, (c, p) in enumerate(zip(self.conns, self.procs)):
                    try:       # wait until the worker has closed its slot handles
                        while True:
                            msg = self._recv(c, p, 60)
                            if msg[0] == "ended":
                                self.last_cpu += msg[1]
                                if w == 0 and msg[2] is not None:
                                    self.last_report.update(msg[2])
                                break
                    except WorkerStartError:
                        self.closed = True         # broken: rebuilt on the next render
                for b in blocks:
                    b.close()
                    b.unlink()
                if self.closed:
                    self.closed = False
                    self.close()

    def _loop(self, jobs, blocks, spw, consume, cancelled, on_cancel, skip_queued=False):
        """Hand out the jobs and consume their results in job order.

        A worker's slot is freed as soon as its result has arrived (its arrays
        are copied out of the slot), not when the result's turn comes: with
        jobs of unequal cost (BIDIR's passes with and without light subpaths,
        one pass per job on small images) a worker would otherwise wait for a
        slower one's earlier job with its own slots full (at c = 1/2 on 80x60:
        1.45 of 2 CPU-seconds busy).  Results that arrive early wait in
        ``early``; at most ``count`` of them beyond the slots (each holds a
        batch's splat image).

        While the next job waits (BIDIR's pilot, ``_Jobs.ready``), a worker
        with nothing in flight takes the next job as ``jobs.guess`` has it
        (the pilot's provisional choice).  Once the choice is made, the
        guessed jobs that are the jobs themselves (``same_job``) count as
        sent; the others' results are dropped, and the jobs are sent again."""
        from multiprocessing.connection import wait
        free = [(w, s) for s in range(spw) for w in range(self.count)]
        ready = getattr(jobs, "ready", None)
        guess = getattr(jobs, "guess", None) if ready is not None else None
        # per worker, in the order sent: (job no., slot, sent ahead on a guess)
        inflight = [[] for _ in range(self.count)]
        early = {}              # job no. -> its message, arrived before its turn
        guessed = {}            # jobs sent on a guess, before the choice: job no. -> the guess
        guessed_msgs = {}       # their results that arrived before the choice
        settled = {}            # guessed jobs still in flight after it: job no. -> kept
        self.last_guessed = [0, 0]      # guessed jobs kept, dropped
        ahead = self.count * (spw + 1)   # jobs sent and not yet consumed, at most
        nxt = head = 0          # next job to send, next to consume
        stop = False
        hit_cancel = False
        skipped = False         # a job was skipped: no later job is consumed (job order)
        last = [None] * self.count   # when each worker's latest result arrived
        self.last_tail = 0.0
        def send(w, s, job):
            recs = None
            if w == 0 and self._records:     # worker 0's tracer: the totals, in job order
                recs, self._records = self._records, []
            self.conns[w].send(("job", job, s, recs))

        while True:
            if guessed and ready(nxt):
                # the choice is made: the guessed jobs (nxt, nxt + 1, ..) that
                # are the jobs themselves are sent, from the first other one on
                # none is
                keep = True
                for j in sorted(guessed):
                    keep = keep and j == nxt and same_job(jobs[j], guessed[j])
                    self.last_guessed[0 if keep else 1] += 1
                    if keep:
                        nxt += 1
                    if j in guessed_msgs:
                        msg = guessed_msgs.pop(j)
                        if keep:
                            early[j] = (jobs[j], msg)
                    else:
                        settled[j] = keep
                guessed.clear()
            # (BIDIR: the passes after the pilot wait for its choice, _Jobs.ready)
            while (nxt < len(jobs) and free and not stop and nxt - head < ahead
                   and (ready is None or ready(nxt))):
                pick = pick_slot(free, inflight, len(jobs) - nxt)
                if pick is None:
                    break
                w, s = free.pop(pick)
                send(w, s, jobs[nxt])
                inflight[w].append((nxt, s, False))
                nxt += 1
            if guess is not None and not stop and nxt < len(jobs) and not ready(nxt):
                for w in range(self.count):
                    slot = next((i for i, (fw, _) in enumerate(free) if fw == w), None)
                    if inflight[w] or slot is None:
                        continue
                    j = nxt + len(guessed)
                    g = guess(j)
                    if g is None:
                        break
                    _, s = free.pop(slot)
                    send(w, s, g)
                    inflight[w].append((j, s, True))
                    guessed[j] = g
            if head == nxt and not any(inflight):
                # the workers' idle time at the end: each one's wait from its
                # last result to the render's last (worker-seconds)
                done = [t for t in last if t is not None]
                if done:
                    self.last_tail = sum(max(done) - t for t in done)
                break
            # 1. Whatever has arrived (each worker answers its jobs in order).
            # (results of guessed jobs kept when the choice came may wait in
            # ``early`` with nothing in flight: then straight on to step 2)
            busy = [w for w in range(self.count) if inflight[w]]
            got = wait([self.conns[w] for w in busy], 0.0 if head in early else 0.02)
            if not got and head not in early:
                for w in busy:
                    if not self.procs[w].is_alive():
                        raise RuntimeError(f"render worker {w} died "
                                           f"(exit code {self.procs[w].exitcode})")
                if not stop and cancelled():
                    stop = True
                    self.control.buf[0] = 1
                    on_cancel()
                continue
            for w in busy:
                if self.conns[w] not in got:
                    continue
                k, s, on_guess = inflight[w].pop(0)
                msg = self.conns[w].recv()
                last[w] = time.perf_counter()
                if msg[0] == "error":
                    raise RuntimeError(f"render worker {w} failed:\n{msg[1]}")
                if msg[0] == "cancelled":
                    stop = hit_cancel = True
                    self.control.buf[0] = 1
                elif msg[0] == "done":
                    _, layout, encoded, dt, wstats = msg
                    if layout is None:         # sent through the pipe (larger than a slot)
                        encoded, arrays = encoded
                    else:                      # copied out of the slot, so it can take a job
                        arrays = unpack_arrays(layout, blocks[w * spw + s].buf)
                    msg = ("done", encoded, arrays, dt, wstats)
                free.append((w, s))
                if on_guess:
                    if k in guessed:                 # before the choice
                        guessed_msgs[k] = msg
                    elif settled.pop(k):             # kept (dropped: nothing more)
                        early[k] = (jobs[k], msg)
                    continue
                early[k] = (jobs[k], msg)
            # 2. Consume in job order.
            while head in early:
                job, msg = early.pop(head)
                head += 1
                if msg[0] == "cancelled":
                    continue
                if msg[0] == "skipped":
                    skipped = True
                    continue
                if skipped:                        # finished after a skipped one: dropped
                    continue
                _, encoded, arrays, dt, wstats = msg
                if encoded is not None:
                    self._records.append(encoded[:2])
                if consume(job, arrays, encoded, dt, wstats):
                    stop = True             # time limit or Esc: submit no more; jobs in flight
                    if skip_queued:         # finish (skip_queued: the running ones only),
                        self.control.buf[1] = 1
                    if cancelled():         # unless it was Esc (then they stop early)
                        self.control.buf[0] = 1
        return hit_cancel


def same_job(a, b) -> bool:
    """Whether two job tuples are the same job (numbers, or arrays of them)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if x is None or y is None or not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


def pick_slot(free, inflight, left):
    """Which of the ``free`` (worker, slot) pairs takes the next job (an index
    into ``free``), or None to hold it back.  The first free slot, as long
    as more jobs are left than workers.  For the last ones (``left`` <= the
    worker count) only a worker with nothing in flight gets a job: queued
    behind a running one, the job would wait for that worker while another
    one idles (on this machine a core's speed changes from moment to
    moment).  The image does not depend on it: results are summed in job
    order."""
    if left > len(inflight):
        return 0
    for i, (w, _) in enumerate(free):
        if not inflight[w]:
            return i
    return None


DEADLINE_AT = 8          # the control block's bytes 8-15: the time limit's end (float64)


def set_deadline(buf, t):
    struct.pack_into("d", buf, DEADLINE_AT, t)


def deadline(buf) -> float:
    """The end of this render's time limit in ``time.perf_counter`` seconds
    (inf: none, or the parent's clock is not the real one)."""
    return struct.unpack_from("d", buf, DEADLINE_AT)[0]


_POOL = None
_POOL_LOCK = threading.Lock()
_FAILED = None           # the reason workers could not start, once known


def get_pool(scene, count, executable=None, cancel=None):
    """The shared pool for this geometry and worker count (rebuilt when either changes).

    Raises WorkerStartError (and remembers it: later renders go straight to threads),
    or Cancelled when ``cancel()`` turns true while the workers start or build
    (the pool is then closed: it is rebuilt on the next render)."""
    global _POOL, _FAILED
    if executable is None:
        executable = os.environ.get("PLANELIGHT_PYTHON") or None
        shared = True
    else:
        shared = False
    with _POOL_LOCK:
        if shared and _FAILED is not None:
            raise WorkerStartError(_FAILED)
        if shared and _POOL is not None:
            if _POOL.alive() and _POOL.count == count:
                try:
                    _POOL.load(scene, cancel)
                    return _POOL
                except WorkerStartError:
                    pass
                except BaseException:       # Cancelled mid-build: these workers are busy
                    _POOL.close(wait=False)
                    _POOL = None
                    raise
            _POOL.close()
            _POOL = None
        try:
            pool = WorkerPool(scene, count, executable=executable, cancel=cancel)
        except WorkerStartError as err:
            if shared:
                _FAILED = str(err)
            raise
        if shared:
            _POOL = pool
        return pool


_FALLBACK_SAID = False


def note_fallback(executable=None) -> bool:
    """True the first time the thread fallback is used (the warning is said once)."""
    global _FALLBACK_SAID
    if executable is not None:
        return True                 # a one-off pool (tests): always say it
    first = not _FALLBACK_SAID
    _FALLBACK_SAID = True
    return first


def forget_failure():
    """Try to start workers again on the next render (and warn again if they fail)."""
    global _FAILED, _FALLBACK_SAID
    with _POOL_LOCK:
        _FAILED = None
        _FALLBACK_SAID = False


def shutdown():
    """End the shared pool's workers (unregister(), interpreter exit)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is not None:
            _POOL.close()
            _POOL = None


atexit.register(shutdown)

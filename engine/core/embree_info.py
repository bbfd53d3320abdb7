"""Which Embree library this process uses (diagnostics; no bpy, no numpy).

Blender loads a ``libembree4`` of its own (the bpy wheel ships one in
``bpy/lib``; Debian's Blender links the system one), and embreex bundles
another (``embreex.libs/libembree4-<hash>.so.4``, renamed by auditwheel but
exporting the same unversioned ``rtc*`` symbols).  When a Blender
*executable* links Embree, that copy sits in the global symbol scope, which
the dynamic linker searches before a Python extension's own dependencies: the
``rtc*`` calls of embreex then bind to Blender's Embree although embreex's copy
is mapped too.  (Under the bpy *module* Blender's copy is loaded RTLD_LOCAL by
Python and embreex keeps its own.)  Mixing two Embree builds like this is a
known cause of crashes in other render add-ons, so we report it.

- ``loaded_embree_libraries()``: paths of the Embree libraries mapped into the
  process (Linux: ``/proc/self/maps``; elsewhere an empty list).
- ``embreex_bindings()``: for a few ``rtc*`` functions embreex calls, the
  library the call really goes to, read from embreex's relocated GOT slots
  (Linux x86-64/aarch64 ELF); ``None`` where that cannot be read.
- ``embree_version(path)``: the version a given, already loaded, library
  reports through ``rtcGetDeviceProperty``.
- ``report()`` / ``summary()``: all of it as a dict / one log line.
- ``known_answer_checks()``: a few ray queries with exact answers through
  whatever Embree embreex's calls are bound to (needs numpy and embreex), for
  places without the test suite, e.g. inside a real Blender executable
  (``make test-blender``).

Only ``embreex`` is imported (by ``embreex_bindings`` and ``report``); nothing
here changes what is loaded, except that ``embree_version`` creates and
releases one Embree device in the library it asks.
"""
from __future__ import annotations

import ctypes
import os
import re
import struct
import sys

_EMBREE_NAME = re.compile(r"^(lib)?embree\d*([-.][^/]*)?\.(so(\.\d+)*|dylib|dll)$", re.I)

# (embreex extension module, function it imports from Embree)
_PROBES = (
    ("embreex.rtcore", "rtcNewDevice"),
    ("embreex.rtcore_scene", "rtcNewScene"),
    ("embreex.rtcore_scene", "rtcIntersect1"),
    ("embreex.rtcore_scene", "rtcOccluded1"),
    ("embreex.mesh_construction", "rtcNewGeometry"),
)

# Relocation types whose GOT slot holds the resolved symbol address.
_GOT_RELOCS = {6, 7,          # x86-64: GLOB_DAT, JUMP_SLOT
               1025, 1026}    # aarch64: GLOB_DAT, JUMP_SLOT

_RTC_DEVICE_PROPERTY_VERSION = 0


def _mappings():
    """[(start, file offset, path)] of file-backed mappings, or [] off Linux."""
    out = []
    try:
        with open("/proc/self/maps") as fh:
            for line in fh:
                parts = line.split(None, 5)
                if len(parts) < 6 or not parts[5].startswith("/"):
                    continue
                start = int(parts[0].split("-")[0], 16)
                out.append((start, int(parts[2], 16), parts[5].rstrip("\n")))
    except OSError:
        return []
    return out


def _is_embree(path: str) -> bool:
    return bool(_EMBREE_NAME.match(os.path.basename(path)))


def loaded_embree_libraries() -> list:
    """Real paths of the Embree libraries mapped into this process, sorted.

    Linux only (``/proc/self/maps``); an empty list elsewhere or if none is
    loaded yet (embreex loads its copy when it is imported).
    """
    seen = set()
    for _start, _off, path in _mappings():
        path = path.replace(" (deleted)", "")
        if _is_embree(path):
            seen.add(os.path.realpath(path))
    return sorted(seen)


def embree_version(path: str):
    """``"major.minor.patch"`` reported by the already loaded library at path.

    Asks that very library (``dlopen(RTLD_NOLOAD)`` + ``dlsym`` on its
    handle), creating and releasing one device.  None if it is not loaded or
    does not answer.
    """
    try:
        mode = getattr(os, "RTLD_NOLOAD", 0) | getattr(os, "RTLD_NOW", 0)
        lib = ctypes.CDLL(path, mode=mode)
        new = lib.rtcNewDevice
        new.restype, new.argtypes = ctypes.c_void_p, [ctypes.c_char_p]
        get = lib.rtcGetDeviceProperty
        get.restype, get.argtypes = ctypes.c_ssize_t, [ctypes.c_void_p, ctypes.c_int]
        rel = lib.rtcReleaseDevice
        rel.restype, rel.argtypes = None, [ctypes.c_void_p]
    except (OSError, AttributeError):
        return None
    dev = new(None)
    if not dev:
        return None
    try:
        v = int(get(dev, _RTC_DEVICE_PROPERTY_VERSION))
    finally:
        rel(dev)
    if v <= 0:
        return None
    return f"{v // 10000}.{v // 100 % 100}.{v % 100}"


# ---------------------------------------------------------------------------
# where embreex's calls go: read the relocated GOT slot of a symbol

class _DlInfo(ctypes.Structure):
    _fields_ = [("dli_fname", ctypes.c_char_p), ("dli_fbase", ctypes.c_void_p),
                ("dli_sname", ctypes.c_char_p), ("dli_saddr", ctypes.c_void_p)]


def _dladdr_path(addr: int):
    for name in (None, "libdl.so.2"):
        try:
            fn = ctypes.CDLL(name).dladdr
            break
        except (OSError, AttributeError):
            fn = None
    if fn is None:
        return None
    fn.restype, fn.argtypes = ctypes.c_int, [ctypes.c_void_p, ctypes.POINTER(_DlInfo)]
    info = _DlInfo()
    if not fn(ctypes.c_void_p(addr), ctypes.byref(info)) or not info.dli_fname:
        return None
    return os.path.realpath(info.dli_fname.decode("utf-8", "replace"))


def _elf_got_slots(path: str, symbols):
    """{symbol: (GOT slot virtual address relative to the load base)} and the
    page-aligned vaddr of the first PT_LOAD; 64-bit little-endian ELF only."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        return {}, 0
    (e_phoff, e_shoff) = struct.unpack_from("<QQ", data, 0x20)
    (e_phentsize, e_phnum, e_shentsize, e_shnum) = struct.unpack_from("<HHHH", data, 0x36)
    first_load = None
    for i in range(e_phnum):
        p_type, _flags, p_offset, p_vaddr = struct.unpack_from("<IIQQ", data, e_phoff + i * e_phentsize)
        if p_type == 1 and first_load is None:          # PT_LOAD
            first_load = p_vaddr - p_offset
    sections = []
    for i in range(e_shnum):
        (_name, sh_type, _fl, _addr, sh_offset, sh_size, sh_link, _info, _al, sh_entsize) = \
            struct.unpack_from("<IIQQQQIIQQ", data, e_shoff + i * e_shentsize)
        sections.append((sh_type, sh_offset, sh_size, sh_link, sh_entsize))
    wanted = set(symbols)
    found = {}
    for sh_type, off, size, link, ent in sections:
        if sh_type != 4 or not ent:                       # SHT_RELA
            continue
        s_type, s_off, s_size, s_link, s_ent = sections[link]
        if s_type != 11:                                  # SHT_DYNSYM
            continue
        str_off = sections[s_link][1]
        for k in range(size // ent):
            r_offset, r_info, _addend = struct.unpack_from("<QQq", data, off + k * ent)
            sym, typ = r_info >> 32, r_info & 0xFFFFFFFF
            if typ not in _GOT_RELOCS or sym == 0:
                continue
            st_name = struct.unpack_from("<I", data, s_off + sym * s_ent)[0]
            end = data.index(b"\0", str_off + st_name)
            name = data[str_off + st_name:end].decode("ascii", "replace")
            if name in wanted and name not in found:
                found[name] = r_offset
    return found, (first_load or 0)


def _load_base(path: str, first_load_vaddr: int):
    real = os.path.realpath(path)
    starts = [s for s, off, p in _mappings() if off == 0 and os.path.realpath(p) == real]
    if not starts:
        return None
    return min(starts) - (first_load_vaddr & ~0xFFF)


def embreex_bindings():
    """{"module:function": real path of the library that call goes to}.

    Imports embreex.  Returns None where this cannot be determined (not
    Linux, not ELF64, or embreex missing).
    """
    if not sys.platform.startswith("linux"):
        return None
    try:
        import importlib
        mods = {m: importlib.import_module(m) for m in {m for m, _ in _PROBES}}
    except ImportError:
        return None
    out = {}
    for modname, sym in _PROBES:
        path = getattr(mods[modname], "__file__", None)
        if not path:
            continue
        try:
            slots, first_load = _elf_got_slots(path, [sym])
        except (OSError, struct.error, ValueError, IndexError):
            continue
        base = _load_base(path, first_load)
        if sym not in slots or base is None:
            continue
        addr = ctypes.c_void_p.from_address(base + slots[sym]).value
        target = _dladdr_path(addr) if addr else None
        if target and os.path.realpath(target) == os.path.realpath(path):
            target = None                                 # lazy slot, not bound yet
        out[f"{modname}:{sym}"] = target
    return out or None


def report() -> dict:
    """Everything above as a plain dict (JSON-serialisable)."""
    bindings = embreex_bindings()          # imports embreex first, so its copy is mapped
    libs = loaded_embree_libraries()
    targets = sorted({t for t in (bindings or {}).values() if t})
    own = [p for p in libs if "embreex" in p]
    return {
        "libraries": [{"path": p, "version": embree_version(p),
                       "bundled_with_embreex": "embreex" in p} for p in libs],
        "embreex_bindings": bindings,
        "embreex_uses": targets,
        "embreex_own": own,
        # True when embreex's calls go (even partly) to an Embree it did not bring.
        "foreign_embree": bool(targets) and any(t not in own for t in targets),
    }


def summary(info: dict | None = None) -> str:
    """One line for a log or a Blender report."""
    info = info or report()
    libs = ", ".join(f"{os.path.basename(x['path'])} {x['version'] or '?'}"
                     for x in info["libraries"]) or "none found"
    uses = ", ".join(os.path.basename(p) for p in info["embreex_uses"]) or "unknown"
    line = f"Embree loaded: {libs}; embreex calls go to: {uses}"
    if info["foreign_embree"]:
        line += " (NOT the copy bundled with embreex)"
    return line


# ---------------------------------------------------------------------------
# ray queries with exact answers (for a real Blender, where pytest is absent)

def known_answer_checks(tol: float = 1e-5) -> dict:
    """Intersect, miss and occlusion queries on a known triangle pair.

    Geometry: the square [0, 2] x [0, 2] at z = 1, triangles (0, 1, 2) and
    (0, 2, 3) of (0,0,1) (2,0,1) (2,2,1) (0,2,1).  Returns ``{"ok", "n",
    "failures"}``; a wrong t, u, v or primID, a hit where none is, or a wrong
    occlusion answer is a failure (a foreign or ABI-incompatible Embree shows
    up here).  Imports numpy and embreex.
    """
    import numpy as np
    from embreex import mesh_construction, rtcore_scene

    scene = rtcore_scene.EmbreeScene()
    verts = np.array([[0, 0, 1], [2, 0, 1], [2, 2, 1], [0, 2, 1]], np.float32)
    tris = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    mesh_construction.TriangleMesh(scene, verts, tris)
    arr = lambda a: np.ascontiguousarray(np.array(a, np.float32))  # noqa: E731
    # (origin, direction, primID, t, u, v); u, v barycentrics of vertices 1 and 2
    hits = [((1.5, 0.5, 3.0), (0, 0, -1), 0, 2.0, 0.5, 0.25),
            ((0.5, 1.5, -1.0), (0, 0, 1), 1, 2.0, 0.25, 0.5),
            ((-0.5, 0.2, 3.0), (0.6, 0.0, -0.8), 0, 2.5, 0.4, 0.1)]
    misses = [((3.0, 3.0, 2.0), (0, 0, -1)), ((1.0, 1.0, 2.0), (0, 0, 1)),
              ((-1.0, 1.0, 1.5), (1, 0, 0))]
    occl = [((1.5, 0.5, 3.0), (0, 0, -1), 5.0, True),
            ((1.5, 0.5, 3.0), (0, 0, -1), 1.5, False),
            ((3.0, 3.0, 2.0), (0, 0, -1), 9.0, False)]
    failures = []
    r = scene.run(arr([h[0] for h in hits]), arr([h[1] for h in hits]), output=True)
    for k, (_o, _d, prim, t, u, v) in enumerate(hits):
        got = (int(r["primID"][k]), float(r["tfar"][k]), float(r["u"][k]), float(r["v"][k]))
        if got[0] != prim or max(abs(got[1] - t), abs(got[2] - u), abs(got[3] - v)) > tol:
            failures.append(f"hit {k}: got {got}, expected {(prim, t, u, v)}")
    r = scene.run(arr([m[0] for m in misses]), arr([m[1] for m in misses]), output=True)
    for k in range(len(misses)):
        if int(r["primID"][k]) != -1:
            failures.append(f"miss {k}: got primID {int(r['primID'][k])}")
    o = scene.run(arr([c[0] for c in occl]), arr([c[1] for c in occl]),
                  dists=arr([c[2] for c in occl]), query="OCCLUDED")
    for k, c in enumerate(occl):
        if (int(o[k]) != -1) != c[3]:
            failures.append(f"occlusion {k}: got {int(o[k])}, expected occluded={c[3]}")
    return {"ok": not failures, "n": len(hits) + len(misses) + len(occl), "failures": failures}

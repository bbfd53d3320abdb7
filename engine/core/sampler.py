"""Sample generators: Owen-scrambled Sobol (SOBOL) and hashed uniforms (RANDOM).

Every uniform is a pure function of (seed, lane, sample index, dimension), so
an image does not depend on threads, batches or workers (DESIGN.md sec. 10).

Interface (what an integrator sees)
-----------------------------------
``make_sampler(kind, seed)`` gives a per-render sampler; per batch,
``sampler.stream(lanes, index)`` binds the batch's lane ids (uint32: pixel
index for camera paths, 0 for light paths) and sample indices (the pass for
camera paths, the global photon index for light paths).  Then
``stream.draw(dim, n, rows)`` returns (len(rows), n) float64 uniforms in
[0, 1): dimensions dim .. dim + n - 1 (n <= 4) of the lanes ``rows`` (indices
into the batch); ``stream.draw32`` the same numbers as (n, len(rows))
float32, one row per dimension (the camera loop's lanes).  Uniforms have 24
bits (float32's mantissa: the largest is 1 - 2^-24), the top 24 bits of the
32-bit values below.  A ``draw`` is one *group*: Sobol's dimensions 0 .. n-1,
with an index shuffle and a value scramble keyed on (seed, lane, dim), so the
first two columns of a group are a (0,2)-sequence and different groups are
independent ("padding", Burley 2020).  Callers put the pair that matters most
in columns 0 and 1.  A ``numpy.random.Generator`` is accepted wherever a
stream is (``as_stream``): it ignores the dimension and draws fresh numbers.

SOBOL, sample i of group dimension j (Burley 2020, "Practical Hash-based
Owen Scrambling", JCGT 9(4)):
    g = hash(seed_lane, dim)                   group seed
    i' = owen(i, g)                            per-lane shuffle of the index
    u_j = owen(sobol_j(i'), hash(g, j)) / 2^32
``owen(x, s)`` is a nested uniform scramble of the bits of x (most
significant first), made as Laine-Karras-style mixing of the bit-reversed
value: every step (add, multiply by an odd number, xor with a multiple of
an even number) changes a bit as a function of the bits below it only.  The
shuffle of the index keeps aligned blocks of 2^k sample indices on aligned
blocks of the Sobol sequence, so any 2^k consecutive samples from an
aligned start are a (0,k,2)-net in columns 0 and 1.

Dimension layout (``dim`` of each draw; slots of 4)
---------------------------------------------------
Camera paths (lane = pixel, index = pass):
    0            film: pixel jitter (x, y); 2-3 reserved (lens, time)
    8v + 0..1    vertex v >= 1, next event estimation: the direction pair
                 (environment rows by the marginal, the column by the
                 conditional, ``Distribution2D.sample_2d``); with suns in
                 the scene the same draw has a third column, the light
                 choice (lights.py); 8v + 2..3 reserved
    8v + 4..7    vertex v, BSDF: direction (x, y), lobe choice (glass
                 reflect/refract), Russian roulette
Light paths (lane 0, index = photon number over the whole render,
pass x photons per pass + i):
    0..3         emission, one 4D draw so point and direction are stratified
                 jointly: plane point (x, y) with the region choice (BOXES
                 box, HULL face) folded into x, direction pair (as NEE);
                 4-5 the plane point of the "PAIRS" emission layout;
                 6 the emitting light (world or a sun, lights.py), only
                 when the scene has suns; 7 reserved
    8v + 0..3    vertex v >= 1: reserved for a connection (BIDIR)
    8v + 4..7    vertex v, BSDF: direction (x, y), lobe choice, roulette
A bidirectional integrator uses the camera layout for its camera subpath
and the light layout for its light subpath; a connection at camera vertex v
can take the reserved camera slot ``8v + 2..3`` and light slot ``8v``.
Draws must not overlap (each ``dim`` keys its own group; a draw at 8v + 2
is independent of the NEE draw at 8v).  A pass of P photons (P = pixels)
is an aligned block only when P is a power of two; the photons of all
passes so far are always a prefix of the one sequence, which is stratified.

Past ``QMC_VERTICES`` the SOBOL sampler falls back to hashed uniforms
(``dim >= QMC_DIMS``, vertex 5 on): there the path has made a dozen earlier
decisions and passed Russian roulette, and stratifying one more pair buys
nothing measurable (bench/bench_qmc_depth.py, 48x36, 32 spp, 4 seeds: PATH
sun-and-sky 13.45 with the fallback against 13.49 all QMC, glass 25.32
against 25.24; QMC on the film only: 99.4 and 47.3), while a Sobol draw
costs about three hashed ones (3.1 against 1.0 ms for 4 dimensions of
16384 lanes, measured once on a loaded machine).

RANDOM: u = hash(seed_lane, index, dim + j) / 2^32, independent uniforms
(statistically what ``Generator.random`` gives; not the same bits).

Cost (issue 11): the bit reversal and the conversion to float are one step
(``reversed_to_unit32``: a 16-bit and an 8-bit table of exact float32
values), the Sobol values come from one (256, n) table row per byte of the
index, and a draw computes only the columns it is asked for (the columns
do not depend on n, so a draw of 2 gives the first 2 columns of a draw of 4).

All arithmetic is uint32 numpy (wrap-around is the intent), valid under
numpy 1.26 and 2.
"""
from __future__ import annotations

import numpy as np

SAMPLERS = ("SOBOL", "RANDOM")

U32 = np.uint32
MASK = 0xFFFFFFFF
INV_2_32 = 1.0 / 4294967296.0

# -- dimension layout (see the module docstring) ------------------------------
SLOT = 4
CAMERA_FILM = 0
EMISSION = 0
EMISSION_LIGHT = 6      # light paths: which light emits (world or a sun), one column
QMC_VERTICES = 4
QMC_DIMS = 8 * (QMC_VERTICES + 1)


def camera_nee(v: int) -> int:
    """First dimension of the NEE draw at camera vertex v >= 1."""
    return 8 * v


def bsdf_dims(v: int) -> int:
    """First dimension of the BSDF draw (direction, lobe, roulette) at vertex v >= 1."""
    return 8 * v + 4


# -- uint32 helpers --------------------------------------------------------------
def _u32(x) -> np.ndarray:
    """uint32 of integers, modulo 2^32 (an integer array's cast wraps the same way)."""
    if isinstance(x, np.ndarray):
        if x.dtype == U32:
            return x
        if x.dtype.kind in "iu":
            return x.astype(U32)
    return np.asarray(x, dtype=np.uint64).astype(U32)


def _reverse_slow(x: np.ndarray) -> np.ndarray:
    x = ((x >> U32(1)) & U32(0x55555555)) | ((x & U32(0x55555555)) << U32(1))
    x = ((x >> U32(2)) & U32(0x33333333)) | ((x & U32(0x33333333)) << U32(2))
    x = ((x >> U32(4)) & U32(0x0F0F0F0F)) | ((x & U32(0x0F0F0F0F)) << U32(4))
    x = ((x >> U32(8)) & U32(0x00FF00FF)) | ((x & U32(0x00FF00FF)) << U32(8))
    return (x >> U32(16)) | (x << U32(16))


_REV16 = _reverse_slow(np.arange(1 << 16, dtype=U32)) >> U32(16)


def reverse_bits(x: np.ndarray) -> np.ndarray:
    """Reverse the 32 bits of every element (uint32 in, uint32 out), by two
    lookups in a 16-bit table (fewer numpy calls than shifts and masks)."""
    x = np.asarray(x, U32)
    out = _REV16.take(x & U32(0xFFFF))
    out <<= U32(16)
    out |= _REV16.take(x >> U32(16))
    return out


def mix32(x: np.ndarray) -> np.ndarray:
    """A full-avalanche bijection of uint32 (xor-shift-multiply finalizer)."""
    x = x ^ (x >> U32(16))
    x *= U32(0x85EBCA6B)
    x ^= x >> U32(13)
    x *= U32(0xC2B2AE35)
    x ^= x >> U32(16)
    return x


def mix_int(x: int) -> int:
    """``mix32`` of a Python int (used for scalar keys; no numpy overflow warnings)."""
    x &= MASK
    x ^= x >> 16
    x = (x * 0x85EBCA6B) & MASK
    x ^= x >> 13
    x = (x * 0xC2B2AE35) & MASK
    return x ^ (x >> 16)


def lane_seeds(seed: int, lanes: np.ndarray) -> np.ndarray:
    """Per-lane uint32 seed from the render seed and the lane id."""
    key = U32(mix_int((int(seed) & MASK) ^ 0x3C6EF372))
    return mix32(mix32(_u32(lanes) ^ key) + U32(0x9E3779B9))


def owen_reversed(x: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Nested uniform scramble in the bit-reversed domain: each bit of x is
    flipped by a hash of (seed, the bits below it), so reversing before and
    after scrambles a value from its most significant bit down.  Every step
    is an add, a multiply by an odd number, or an xor with x times an even
    number (Laine and Karras 2011; Burley 2020, sec. 3)."""
    x = x + seed
    x ^= x * U32(0x6A09E666)
    x *= seed | U32(1)
    x ^= x * U32(0xBB67AE84)
    x += seed >> U32(7)
    x ^= x * U32(0x3C6EF370)
    return x


# -- Sobol dimensions 0..3 -----------------------------------------------------
# Primitive polynomials (degree s, inner coefficients a) and initial direction
# integers m_1..m_s, the first four dimensions of Joe and Kuo's table.
_SOBOL_PARAMS = [None, (1, 0, (1,)), (2, 1, (1, 3)), (3, 1, (1, 3, 1))]


def _direction_numbers(d: int) -> list:
    """32 direction numbers v_k (v_1 = the top bit) of Sobol dimension d."""
    if d == 0:
        return [1 << (31 - k) for k in range(32)]
    s, a, m0 = _SOBOL_PARAMS[d]
    m = list(m0)
    for k in range(s, 32):
        new = m[k - s] ^ (m[k - s] << s)
        for j in range(1, s):
            if (a >> (s - 1 - j)) & 1:
                new ^= m[k - j] << j
        m.append(new)
    return [(m[k] << (31 - k)) & MASK for k in range(32)]


def _byte_tables() -> np.ndarray:
    """(4 dims x 4 bytes x 256) uint32, flat: entry d * 1024 + b * 256 + byte
    is the bit-reversed Sobol value of dimension d for the index whose
    *bit-reversed* form has ``byte`` in byte b and zeros elsewhere.  Sobol is
    linear over GF(2), so the value of any index is the xor of its four
    bytes' entries, and the shuffle's output (bit-reversed) needs no
    reversal before the lookup."""
    out = np.zeros((4, 4, 256), U32)
    byte = np.arange(256, dtype=np.int64)
    for d in range(4):
        v = _reverse_slow(np.array(_direction_numbers(d), U32))   # v[k]: index bit k
        for b in range(4):
            t = np.zeros(256, U32)
            for bit in range(8):
                k = 31 - (8 * b + bit)               # reversed bit 8b + bit is index bit k
                t ^= np.where((byte >> bit) & 1, v[k], U32(0)).astype(U32)
            out[d, b] = t
    return np.ascontiguousarray(out.reshape(-1))


_FLAT = _byte_tables()
# The same tables with dimensions 0..n-1 side by side: _ROWS[n][b][byte] is
# the (n,) row of those dimensions, so one gather per byte serves them all.
_ROWS = [None] + [[np.ascontiguousarray(_FLAT.reshape(4, 4, 256)[:n, b, :].T) for b in range(4)]
                  for n in range(1, 5)]


def sobol_reversed_dims(rev_index: np.ndarray, n: int) -> np.ndarray:
    """(n, len(rev_index)): bit-reversed values of Sobol dimensions 0..n-1 at
    the indices whose bit-reversed forms are ``rev_index``: the xor of one
    (256, n) table row per byte of the index (tables that stay in L1)."""
    r = np.asarray(rev_index, U32)
    # three dimensions are gathered as four (16-byte rows: numpy's take
    # copies those with a fast path, 12-byte rows one memmove each; about
    # 20 % faster), the fourth dropped
    t = _ROWS[4 if n == 3 else n]
    x = t[0].take(r & U32(255), axis=0)
    x ^= t[1].take((r >> U32(8)) & U32(255), axis=0)
    x ^= t[2].take((r >> U32(16)) & U32(255), axis=0)
    x ^= t[3].take(r >> U32(24), axis=0)
    return np.ascontiguousarray(x.T[:n])


# Reversal and conversion to float32 in one step: the top 24 bits of
# reverse(x) are the reversed low 16 bits of x (multiples of 2^-16) and the
# reversed third byte (multiples of 2^-24 below 2^-16): disjoint bits, so the
# float32 sum is exact and at most 1 - 2^-24 (never rounded up to 1).
_UNIT_HI = (_REV16.astype(np.float64) * 2.0 ** -16).astype(np.float32)
_UNIT_LO = ((_REV16[:256] >> U32(8)).astype(np.float64) * 2.0 ** -24).astype(np.float32)
ONE_BELOW = np.float32(1.0 - 2.0 ** -24)       # the largest float32 uniform


def reversed_to_unit32(x: np.ndarray) -> np.ndarray:
    """float32 (reverse_bits(x) >> 8) / 2^24 for uint32 x, without the reversal."""
    u = _UNIT_HI.take(x & U32(0xFFFF))
    y = x >> U32(16)
    y &= U32(255)
    u += _UNIT_LO.take(y)
    return u


def u32_to_unit32(x: np.ndarray) -> np.ndarray:
    """float32 (x >> 8) / 2^24: the top 24 bits of uint32 values, in [0, 1)."""
    return (x >> U32(8)).astype(np.float32) * np.float32(2.0 ** -24)


def sobol(index, d: int) -> np.ndarray:
    """Unscrambled Sobol dimension d as uint32 (value / 2^32 in [0, 1))."""
    return reverse_bits(sobol_reversed_dims(reverse_bits(_u32(index)), d + 1)[d])


# -- samplers ---------------------------------------------------------------------
def _keys(n, a, b):
    return np.array([mix_int(a * j + b) for j in range(n)], U32)[:, None]


_COL_MUL = (_keys(4, 0x2C1B3C6D, 0x297A2D39) | U32(1))
_COL_ADD = _keys(4, 0x68E31DA4, 0xB5297A4D)


class _Sampler:
    """``uniforms32`` is the generator (float32, one row per dimension, the
    layout the integrators use); ``uniforms`` the same numbers as (m, n)
    float64.  A subclass that overrides ``uniforms`` (a test's deliberately
    wrong sampler) is seen through both (``Stream.draw32`` then converts)."""
    kind = ""

    def __init__(self, seed: int = 0):
        self.seed = int(seed)

    def stream(self, lanes, index) -> "Stream":
        return Stream(self, lanes, index)

    def uniforms32(self, lane_seed, index, rev_index, dim, n) -> np.ndarray:
        raise NotImplementedError

    def uniforms(self, lane_seed, index, rev_index, dim, n) -> np.ndarray:
        return self.uniforms32(lane_seed, index, rev_index, dim, n).T.astype(np.float64)

    def _own_uniforms(self) -> bool:
        return type(self).uniforms is _Sampler.uniforms and "uniforms" not in self.__dict__


_RANDOM_KEYS = np.array([mix_int(d * 0x2545F491 + 0x632BE5AB) for d in range(256)], U32)


class RandomSampler(_Sampler):
    """Independent uniforms: u = hash(seed_lane, index, dim) / 2^32 (to 24 bits)."""

    kind = "RANDOM"

    def uniforms32(self, lane_seed, index, rev_index, dim, n):
        base = mix32(lane_seed ^ mix32(index + U32(0x7F4A7C15)))
        if dim + n <= len(_RANDOM_KEYS):
            keys = _RANDOM_KEYS[dim:dim + n]
        else:
            keys = np.array([mix_int((dim + j) * 0x2545F491 + 0x632BE5AB) for j in range(n)], U32)
        return u32_to_unit32(mix32(keys[:, None] ^ base[None, :]))


class SobolSampler(_Sampler):
    """Shuffled, Owen-scrambled Sobol with padding (module docstring).

    The steps are methods so a test can break one of them on an instance
    (``_group_seed``, ``_shuffle_reversed``, ``_scramble``)."""

    kind = "SOBOL"

    def __init__(self, seed: int = 0, qmc_dims: int = QMC_DIMS):
        super().__init__(seed)
        self.qmc_dims = int(qmc_dims)
        self._fallback = RandomSampler(seed)

    def _group_seed(self, lane_seed, dim):
        return mix32(lane_seed ^ U32(mix_int(dim * 0x68E31DA4 + 0x1B56C4E9)))

    def _shuffle_reversed(self, rev_index, g):
        """Owen scramble of the index, in (and out of) the bit-reversed domain."""
        return owen_reversed(rev_index, g)

    def _scramble(self, x_reversed, seed):
        return reverse_bits(owen_reversed(x_reversed, seed))

    def uniforms32(self, lane_seed, index, rev_index, dim, n):
        if n > 4:
            raise ValueError("a draw holds at most 4 dimensions (Sobol 0..3)")
        if dim >= self.qmc_dims:
            return self._fallback.uniforms32(lane_seed, index, rev_index, dim, n)
        g = self._group_seed(lane_seed, dim)
        r = self._shuffle_reversed(rev_index, g)
        # all n dimensions of the group as one (m, n) array (row-major: every
        # step runs over contiguous memory), a scramble seed each
        s = g[None, :] * _COL_MUL[:n] + _COL_ADD[:n]
        s ^= s >> U32(16)
        x = sobol_reversed_dims(r, n)
        if "_scramble" in self.__dict__:         # a test's replacement: final values
            return u32_to_unit32(self._scramble(x, s))
        # owen_reversed, then the reversal fused with the conversion to float
        return reversed_to_unit32(owen_reversed(x, s))


class Stream:
    """The uniforms of one batch: lanes (n,) and sample indices (n,) or scalar."""

    def __init__(self, sampler: _Sampler, lanes, index):
        self.sampler = sampler
        lanes = _u32(np.atleast_1d(lanes))
        idx = _u32(np.asarray(index))
        rev = reverse_bits(idx.reshape(-1)).reshape(idx.shape)
        self._shared_index = idx.ndim == 0
        # One lane id for every row (light paths: lane 0, index = photon): the
        # lane's seed, and with the samplers' own code every per-lane hash of
        # it, is computed once and broadcast (the same numbers).
        self._one_seed = None
        if (idx.ndim and len(lanes) > 1 and type(sampler) in _FAST_SHARED
                and not set(vars(sampler)) - {"seed", "qmc_dims", "_fallback"}
                and lanes[0] == lanes[-1] and not np.any(lanes != lanes[0])):
            self._one_seed = lane_seeds(sampler.seed, lanes[:1])
            self.lane_seed = np.broadcast_to(self._one_seed, lanes.shape)
        else:
            self.lane_seed = lane_seeds(sampler.seed, lanes)
        if idx.ndim == 0:
            idx, rev = np.broadcast_to(idx, lanes.shape), np.broadcast_to(rev, lanes.shape)
        if idx.shape != lanes.shape:
            raise ValueError("lanes and index must have the same length")
        self.index, self.rev_index = idx, rev

    def __len__(self):
        return len(self.lane_seed)

    def _rows(self, rows):
        if self._one_seed is not None:          # (1,): broadcast by the samplers' own code
            if rows is None:
                return self._one_seed, self.index, self.rev_index
            return self._one_seed, self.index.take(rows), self.rev_index.take(rows)
        if rows is None:
            return self.lane_seed, self.index, self.rev_index
        ls = self.lane_seed.take(rows)
        if self._shared_index:          # one sample index for every lane (camera paths)
            m = len(rows)
            if m <= len(self.index):
                return ls, self.index[:m], self.rev_index[:m]
            # more rows than lanes: they repeat (Fresnel splitting, path_tracer)
            return ls, np.full(m, self.index[0], self.index.dtype), \
                np.full(m, self.rev_index[0], self.rev_index.dtype)
        return ls, self.index.take(rows), self.rev_index.take(rows)

    def draw(self, dim: int, n: int, rows=None) -> np.ndarray:
        """(len(rows), n) uniforms of dimensions dim .. dim + n - 1 for ``rows``."""
        ls, idx, rev = self._rows(rows)
        if not len(idx):
            return np.zeros((0, n))
        return self.sampler.uniforms(ls, idx, rev, int(dim), int(n))

    def draw32(self, dim: int, n: int, rows=None) -> np.ndarray:
        """The same uniforms as ``draw``, as (n, len(rows)) float32 in [0, 1):
        one row per dimension."""
        ls, idx, rev = self._rows(rows)
        if not len(idx):
            return np.zeros((n, 0), np.float32)
        if self.sampler._own_uniforms():
            return self.sampler.uniforms32(ls, idx, rev, int(dim), int(n))
        u = self.sampler.uniforms(ls, idx, rev, int(dim), int(n))
        return np.minimum(np.ascontiguousarray(u.T, np.float32), ONE_BELOW)


_FAST_SHARED = (SobolSampler, RandomSampler)


class GeneratorStream:
    """A ``numpy.random.Generator`` behind the stream interface (dimension
    ignored; fresh independent numbers per call), for callers that still
    pass a Generator."""

    def __init__(self, rng: np.random.Generator, n_lanes: int = 0):
        self.rng = rng
        self.n_lanes = int(n_lanes)

    def __len__(self):
        return self.n_lanes

    def draw(self, dim: int, n: int, rows=None) -> np.ndarray:
        m = len(rows) if rows is not None else self.n_lanes
        return self.rng.random((m, n))

    def draw32(self, dim: int, n: int, rows=None) -> np.ndarray:
        m = len(rows) if rows is not None else self.n_lanes
        return self.rng.random((n, m), dtype=np.float32)


def as_stream(rng_or_stream, n_lanes: int = 0):
    """A stream as is; a ``numpy.random.Generator`` wrapped in ``GeneratorStream``."""
    if isinstance(rng_or_stream, np.random.Generator):
        return GeneratorStream(rng_or_stream, n_lanes)
    return rng_or_stream


def make_sampler(kind: str, seed: int = 0) -> _Sampler:
    if kind == "SOBOL":
        return SobolSampler(seed)
    if kind == "RANDOM":
        return RandomSampler(seed)
    raise ValueError(f"unknown sampler {kind!r}; expected one of {SAMPLERS}")

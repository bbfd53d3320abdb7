"""Render settings as the core sees them (DESIGN.md sec. 9).

``ui/properties.py`` owns the Blender PropertyGroup ``scene.planelight``;
``render_engine.py`` copies it into this dataclass so the core and the
benchmarks never need ``bpy``.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

METHODS = ("PATH", "LIGHT", "BIDIR", "VCM")
MIS_HEURISTICS = ("POWER", "BALANCE")
PLANE_DOMAINS = ("DISK", "RECT", "HULL", "BOXES")
DIRECTION_SAMPLINGS = ("UNIFORM", "LUMINANCE", "PRODUCT")
SAMPLERS = ("SOBOL", "RANDOM")          # engine/core/sampler.py


@dataclass
class RenderSettings:
    # BIDIR: within 1.15x of the better of PATH and LIGHT on all 13 chart
    # scenes and 0.43x the best LIGHT on the caustic (README, chart of
    # 2026-12-16 10:33-10:53, issue 10's targets)
    method: str = "BIDIR"
    samples: int = 16            # camera samples per pixel; light paths = samples x pixels
    time_limit: float = 0.0      # seconds, 0 = no limit
    seed: int = 0
    max_bounces: int = 8
    # Default LIGHT variant: the best measured by inefficiency (MSE x time) over
    # the sparse, flat and caustic scenes of bench/bench_light.py (geometric mean
    # 0.45 of DISK + LUMINANCE; HULL + PRODUCT 0.77): BOXES wins ~8x on sparse
    # scenes and stays within a few per cent of HULL where the scene is one box.
    plane_domain: str = "BOXES"
    direction_sampling: str = "PRODUCT"
    threads: int = 0             # 0 = all cores
    # BIDIR developer options (engine/core/bidir.py): the MIS heuristic, and the
    # per-strategy (s, t) images of path depths 0-4 in RenderResult.strategies.
    # BALANCE vs POWER at equal samples (same seeds, 80x60, 8 spp, 4-6 seeds;
    # bench/bench_bidir.py --heuristics, 2026-12-15): balance 2-15 % lower
    # relMSE on 8 of the 10 bench scenes, equal on sparse, but 1.7x higher on
    # the furnace; geometric mean of the ratios 0.99.  A tie; BALANCE kept.
    bidir_heuristic: str = "BALANCE"
    bidir_strategy_images: bool = False
    # The fraction c of BIDIR's passes that trace one light subpath per pixel
    # (bidir.LightFractionPilot): < 0 = automatic (a pilot of PILOT_PASSES
    # passes at c = 1 chooses c from bidir.LIGHT_FRACTIONS), or a fixed c in [0, 1].
    bidir_light_fraction: float = -1.0
    # Camera samples per pass of each pixel whose camera ray meets a mirror or
    # glass first in the pilot's passes (bidir.CAMERA_MULTIPLICITIES,
    # renderer.camera_lanes): 0 = automatic (chosen by the pilot with the
    # light fraction; 1 where no pilot runs), 1-8 fixed (above 1 a pilot runs
    # to find those pixels, also at a fixed light fraction).
    bidir_camera_samples: int = 0
    # Owen-scrambled Sobol (DESIGN.md sec. 10); RANDOM: independent uniforms.
    sampler: str = "SOBOL"
    # VCM (engine/core/vcm.py): initial merge radius in scene units (0 = automatic,
    # one pixel footprint) and its shrink rate, r_i = r_0 (i + 1)^((alpha - 1) / 2).
    vcm_radius: float = 0.0
    vcm_alpha: float = 0.75
    # Fresnel splitting (path_tracer.SPLIT_VERTICES): camera paths trace both
    # lobes at glass seen through glass or directly, in every method; off:
    # one lobe drawn by its Fresnel probability, as before.
    glass_split: bool = True

    def validated(self) -> "RenderSettings":
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; expected one of {METHODS}")
        if self.plane_domain not in PLANE_DOMAINS:
            raise ValueError(f"unknown plane_domain {self.plane_domain!r}")
        if self.direction_sampling not in DIRECTION_SAMPLINGS:
            raise ValueError(f"unknown direction_sampling {self.direction_sampling!r}")
        if self.bidir_heuristic not in MIS_HEURISTICS:
            raise ValueError(f"unknown bidir_heuristic {self.bidir_heuristic!r}")
        if not (math.isfinite(self.bidir_light_fraction) and self.bidir_light_fraction <= 1):
            raise ValueError("bidir_light_fraction must be a number <= 1 (< 0: automatic), "
                             f"got {self.bidir_light_fraction!r}")
        if not (isinstance(self.bidir_camera_samples, int)
                and not isinstance(self.bidir_camera_samples, bool)
                and 0 <= self.bidir_camera_samples <= 8):
            raise ValueError("bidir_camera_samples must be an integer in 0-8 (0: automatic), "
                             f"got {self.bidir_camera_samples!r}")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; expected one of {SAMPLERS}")
        if not (self.vcm_radius >= 0 and math.isfinite(self.vcm_radius)):
            raise ValueError(f"vcm_radius must be >= 0 (0 = automatic), got {self.vcm_radius!r}")
        if not (0 < self.vcm_alpha <= 1):
            raise ValueError(f"vcm_alpha must be in (0, 1], got {self.vcm_alpha!r}")
        if self.samples < 1:
            raise ValueError("samples must be at least 1")
        if self.max_bounces < 0:
            raise ValueError("max_bounces must be >= 0")
        return self

    def worker_count(self) -> int:
        return self.threads if self.threads > 0 else (os.cpu_count() or 1)

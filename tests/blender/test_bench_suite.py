"""The bench suite under bpy: every scene builds and renders with every method
without NaN, and a tiny chart run fills every method x scene x budget cell."""
import json
import os

import numpy as np
import pytest

import bpy  # noqa: F401

from bench import scenes
from bench import chart
from scenekit import recipes

W, H = 16, 12
# every plane region at least once, every direction density at least once
LIGHT_VARIANTS = [("DISK", "UNIFORM"), ("RECT", "LUMINANCE"), ("HULL", "PRODUCT"),
                  ("BOXES", "PRODUCT")]


def test_suite_names_and_statements():
    assert len(scenes.NAMES) == len(set(scenes.NAMES)) >= 10
    for s in scenes.SUITE:
        assert s.breaks and len(s.breaks) > 20
    assert scenes.SPECS["caustic"].caustics
    assert {"furnace", "sky_sun", "caustic", "mirror", "sparse", "flat", "hdr", "interior",
            "sunrise", "courtyard"} <= set(scenes.NAMES)
    assert set(scenes.NAMES) == set(recipes.BENCH)              # a recipe for every statement


@pytest.mark.parametrize("name", scenes.NAMES)
def test_scene_builds_and_renders_without_nan(name):
    from engine.core.renderer import render
    from engine.core.settings import RenderSettings
    from stats import assert_clean
    chart._instrument_film()
    scene = scenes.build(name, W, H)
    assert scene.camera is not None and scene.world is not None
    assert (scene.render.resolution_x, scene.render.resolution_y) == (W, H)
    sd = scenes.export(name, W, H)
    assert sd.num_triangles > 0
    assert not [w for w in sd.warnings if "could not be loaded" in w or "not supported" in w], \
        sd.warnings
    if name not in ("furnace",):
        assert sd.environment.image is not None
    assert scenes.export(name, W, H) is sd                      # cached per process
    runs = [("PATH", "HULL", "PRODUCT")] + [("LIGHT", d, s) for d, s in LIGHT_VARIANTS]
    for method, dom, dirn in runs:
        r = render(sd, RenderSettings(method=method, samples=2, seed=3, plane_domain=dom,
                                      direction_sampling=dirn))
        label = f"{name} {method} {dom}+{dirn}"
        assert r.image.shape == (H, W, 3), label
        assert_clean(r)
        assert chart._NONFINITE["last"] == 0, f"{label}: NaN/Inf in the film accumulators"
        assert r.image.mean() > 0, label


def test_tiny_chart_has_every_cell(tmp_path):
    names = ["furnace", "flat"]
    res = chart.run("tiny", names, out=str(tmp_path), cycles=True, log=lambda s: None)
    with open(tmp_path / "results.json") as f:
        data = json.load(f)
    methods = data["config"]["methods"]
    budgets = data["config"]["budgets"]
    assert "PATH" in methods and "CYCLES" in methods
    assert sum(m.startswith("LIGHT") for m in methods) >= 4
    assert len(budgets) == 2
    cells = {(r["scene"], r["method"], r["budget"]) for r in data["runs"]}
    want = {(n, m, b) for n in names for m in methods for b in budgets}
    assert cells == want and len(data["runs"]) == len(want)
    for r in data["runs"]:
        for key in ("wall", "time", "samples", "rmse", "rel_mse", "nonfinite", "firefly_share"):
            assert r[key] is not None and np.isfinite(r[key]), (r["method"], key)
        assert r["nonfinite"] == 0
    for n in names:
        assert set(data["stability"][n]) == set(methods)
        for m in methods:
            assert data["stability"][n][m]["verdict"]
    assert "stability" in data["stability_table"]
    # issue 10's target table: one more seed of PATH, every LIGHT row and BIDIR
    # at the largest budget, and each row the mean of both seeds
    targeted = {m for m in methods if m in ("PATH", "BIDIR") or m.startswith("LIGHT")}
    assert {(r["scene"], r["method"]) for r in data["target_runs"]} == \
        {(n, m) for n in names for m in targeted}
    assert all(r["budget"] == budgets[-1] and r["seed"] == 201 for r in data["target_runs"])
    assert [r["scene"] for r in data["bidir_targets"]] == names
    for row in data["bidir_targets"]:
        assert row["seeds"] == 2 and np.isfinite(row["ratio_to_better"])
    for f in ["results.csv", "overview.png"] + [f"chart_{n}.png" for n in names] + \
             [f"strip_{n}.png" for n in names]:
        assert os.path.getsize(tmp_path / f) > 0, f
    assert res["mode"] == "tiny"

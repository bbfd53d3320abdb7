"""``demo/demo.py`` end to end, tiny: the same script ``make demo`` runs."""
import os
import subprocess
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_demo_writes_exr_and_png(tmp_path):
    exr, png = tmp_path / "demo.exr", tmp_path / "demo.png"
    proc = subprocess.run(
        [sys.executable, os.path.join(REPO, "demo", "demo.py"), "--exr", str(exr),
         "--png", str(png), "--samples", "2", "--resolution", "64x36"],
        capture_output=True, text=True, timeout=300, cwd=str(tmp_path))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Pass" in proc.stdout and "Done in" in proc.stdout       # progress was printed
    from engine.core.exr_io import read_exr
    img = read_exr(str(exr))
    assert img.shape == (36, 64, 3) and np.isfinite(img).all() and img.mean() > 0.05
    with open(png, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    # the sun lights the ground: bottom half (row 0 = bottom) is not black
    assert img[:18].mean() > 0.05

"""Linear image I/O with OpenEXR.

Arrays are (H, W, 3) float with row 0 at the bottom (Blender's order); EXR
stores the top row first, so rows are flipped on the way in and out.
"""
from __future__ import annotations

import numpy as np
import OpenEXR


def write_exr(path: str, image: np.ndarray, header: dict | None = None) -> None:
    img = np.ascontiguousarray(np.asarray(image, np.float32)[::-1])
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"expected (H, W, 3|4) image, got {img.shape}")
    names = "RGBA"[: img.shape[2]]
    channels = {c: np.ascontiguousarray(img[:, :, i]) for i, c in enumerate(names)}
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    if header:
        hdr.update({k: str(v) for k, v in header.items()})
    with OpenEXR.File(hdr, channels) as f:
        f.write(path)


def read_exr(path: str, top_row_first: bool = False) -> np.ndarray:
    """(H, W, 3) float32 RGB; bottom row first unless ``top_row_first``."""
    with OpenEXR.File(path) as f:
        ch = f.channels()
        if "RGB" in ch or "RGBA" in ch:
            px = ch["RGBA" if "RGBA" in ch else "RGB"].pixels
            rgb = np.asarray(px, np.float32)[:, :, :3]
        else:
            keys = [k for k in ("R", "G", "B") if k in ch]
            if not keys:
                keys = [sorted(ch)[0]] * 3
            rgb = np.stack([np.asarray(ch[k].pixels, np.float32) for k in keys], axis=-1)
            if rgb.shape[2] == 1:
                rgb = np.repeat(rgb, 3, axis=2)
    rgb = np.ascontiguousarray(rgb)
    return rgb if top_row_first else np.ascontiguousarray(rgb[::-1])

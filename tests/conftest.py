import os

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def write_frames(folder, frames, *, fmt="tif", prefix="f"):
    """Write 2-D arrays as single-page files f0.tif, f1.tif, ... (natural order)."""
    import tifffile

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, f in enumerate(frames):
        p = folder / f"{prefix}{k}.{fmt}"
        if fmt == "png":
            import cv2

            cv2.imwrite(str(p), f)
        else:
            tifffile.imwrite(p, f)
        paths.append(p)
    return paths


def speckle_frames(rng, n, shape=(128, 160), *, dtype=np.uint16, hot=None, scale=3000.0):
    """Cheap speckle-like frames: a fixed random pattern, slightly perturbed each frame;
    ``hot`` maps frame index k -> list of (row slice, col slice) regions redrawn at frame k."""
    base = rng.exponential(scale, size=shape)
    frames = []
    cur = base.copy()
    for k in range(n):
        cur = cur + rng.normal(0, 0.02 * scale, size=shape) * 0.3
        for sl in (hot or {}).get(k, []):
            cur[sl] = rng.exponential(scale, size=cur[sl].shape)
        f = np.clip(cur, 0, np.iinfo(dtype).max if np.issubdtype(dtype, np.integer) else np.inf)
        frames.append(f.astype(dtype))
    return frames

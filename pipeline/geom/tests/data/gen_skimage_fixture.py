#!/usr/bin/env python3
"""Regenerates skimage_raster.txt: pixel counts that skimage.draw.polygon gives for quad pairs,
used by tests/skimage_fixture.rs to check iou_raster_corners against the real thing.

    python3 -m venv /tmp/v && /tmp/v/bin/pip install numpy scikit-image
    /tmp/v/bin/python gen_skimage_fixture.py > skimage_raster.txt

Line format: h w (or "- -" for no shape), 8 numbers for quad A (x0 y0 .. x3 y3, x = column,
y = row), 8 for quad B, then |A n B| and |A u B| in pixels.
"""
import math

import numpy as np
import skimage
from skimage.draw import polygon


def corners(cx, cy, L, W, a):
    ux, uy, vx, vy = math.cos(a), -math.sin(a), math.sin(a), math.cos(a)
    return np.array([[cx + s * L / 2 * ux + t * W / 2 * vx, cy + s * L / 2 * uy + t * W / 2 * vy]
                     for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def counts(p1, p2, shape):
    rr1, cc1 = polygon(p1[:, 1], p1[:, 0], shape)
    rr2, cc2 = polygon(p2[:, 1], p2[:, 0], shape)
    s1 = set(zip(rr1.tolist(), cc1.tolist()))
    s2 = set(zip(rr2.tolist(), cc2.tolist()))
    assert len(s1) == len(rr1) and len(s2) == len(rr2)
    return len(s1 & s2), len(s1 | s2)


def main():
    rng = np.random.default_rng(20260514)
    cases = []

    def pair(lo, hi, lmin, lmax, wmin, wmax, jitter):
        cx, cy = rng.uniform(lo, hi, 2)
        L, W, a = rng.uniform(lmin, lmax), rng.uniform(wmin, wmax), rng.uniform(-math.pi / 2, math.pi / 2)
        A = corners(cx, cy, L, W, a)
        B = corners(cx + rng.normal(0, jitter), cy + rng.normal(0, jitter), L * rng.uniform(0.7, 1.3),
                    W * rng.uniform(0.7, 1.3), a + rng.normal(0, 0.3))
        return A, B

    for _ in range(120):  # the benchmark distribution, float corners
        cases.append((None,) + pair(40, 184, 10, 80, 5, 40, 8))
    for _ in range(100):  # Cornell style: corners rounded to integers
        A, B = pair(20, 100, 5, 60, 3, 30, 5)
        cases.append((None, np.round(A), np.round(B)))
    for _ in range(40):  # axis-aligned integer boxes, often touching / sharing lines
        x0, y0 = rng.integers(0, 30, 2)
        w, h = rng.integers(1, 15, 2)
        dx, dy = rng.integers(-w - 1, w + 2), rng.integers(-2, 3)
        A = np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]], float)
        B = A + np.array([dx, dy], float)
        if rng.uniform() < 0.5:
            B = B[[1, 2, 3, 0]]
        cases.append((None, A, B))
    for _ in range(40):  # partly off the image, with and without a shape
        A, B = pair(-10, 40, 10, 50, 5, 25, 6)
        if rng.uniform() < 0.5:
            A, B = np.round(A * 2) / 2, np.round(B * 2) / 2
        shape = (int(rng.integers(5, 40)), int(rng.integers(5, 40))) if rng.uniform() < 0.7 else None
        cases.append((shape, A, B))
    for _ in range(40):  # tiny rectangles
        cases.append((None,) + pair(5, 15, 0.3, 4, 0.3, 3, 1))
    for _ in range(10):  # degenerate: zero jaw, integer and float
        A, B = pair(5, 30, 4, 20, 0, 0, 0)
        if rng.uniform() < 0.5:
            A, B = np.round(A), np.round(B)
        cases.append((None, A, B))

    print("# skimage", skimage.__version__, "numpy", np.__version__)
    for shape, A, B in cases:
        inter, union = counts(A, B, shape)
        sh = "- -" if shape is None else "%d %d" % shape
        nums = " ".join(repr(float(v)) for v in np.concatenate([A.ravel(), B.ravel()]))
        print(sh, nums, inter, union)


if __name__ == "__main__":
    main()

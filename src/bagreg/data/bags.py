"""Parametric packaging-bag (sack) surfaces.

A filled sack lying flat is modelled as a pillow: its top surface rises from the seam at the
rim to a flat-ish crown, ``z(x, y) = h * g(2x / L) * g(2y / W)`` with
``g(u) = (1 - |u|^p)^(1/2)``. The bag frame has its origin at the centre of the seam plane,
x along the length, y along the width, z up (out of the top surface). A sack is symmetric
under a half turn about z, which ``SACK_SYMMETRIES`` records.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: rotations of the bag frame that map a sack onto itself: identity and 180 degrees about z
SACK_SYMMETRIES = np.array([np.eye(3), np.diag([-1.0, -1.0, 1.0])])


@dataclass(frozen=True)
class SackShape:
    """Size of a filled sack in metres and how sharply its top falls off toward the seams.

    Attributes:
        length: seam-to-seam extent along x.
        width: extent along y.
        height: height of the top surface's crown above the seam plane.
        flatness: the exponent p of the profile; larger is flatter on top, steeper at the rim.
    """

    length: float = 0.80
    width: float = 0.50
    height: float = 0.12
    flatness: float = 4.0

    def top_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height ``z`` of the top surface at bag-frame ``(x, y)`` (0 outside the footprint)."""
        u = np.clip(np.abs(2 * x / self.length), 0, 1)
        v = np.clip(np.abs(2 * y / self.width), 0, 1)
        g = np.sqrt(1 - u**self.flatness) * np.sqrt(1 - v**self.flatness)
        return self.height * g


def sample_sack_top(shape: SackShape, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points ``(n, 3)`` on the top surface of the sack, in the bag frame.

    Points are drawn uniformly over the footprint and kept with probability proportional to
    the surface's area element, so their density is close to uniform on the surface.
    """
    out = []
    count = 0
    while count < n:
        m = 2 * (n - count) + 64
        x = rng.uniform(-shape.length / 2, shape.length / 2, m)
        y = rng.uniform(-shape.width / 2, shape.width / 2, m)
        eps = 1e-4
        z = shape.top_height(x, y)
        zx = (shape.top_height(x + eps, y) - shape.top_height(x - eps, y)) / (2 * eps)
        zy = (shape.top_height(x, y + eps) - shape.top_height(x, y - eps)) / (2 * eps)
        area = np.sqrt(1 + zx**2 + zy**2)
        keep = rng.random(m) < area / min(area.max(), 20.0)
        pts = np.stack([x, y, z], axis=1)[keep]
        out.append(pts)
        count += len(pts)
    return np.concatenate(out)[:n]

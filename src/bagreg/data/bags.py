"""Parametric packaging-bag (sack) surfaces, the eight templates, and their deformations.

A filled sack lying flat is modelled by its top surface, the part a camera above it sees:
``z(x, y) = h * g(2x / L) * g(2y / W)`` with ``g(u) = (1 - |u|^p)^(1/2)`` rising from the
seam at the rim to a flat-ish crown. The bag frame has its origin at the centre of the seam
plane, x along the length, y along the width, z up. A sack is symmetric under a half turn about
z (``SACK_SYMMETRIES``). Real sacks are not their template: ``Deformation`` bends, twists,
dents, wrinkles and under-fills them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bagreg.errors import BagregError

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


#: eight sack templates of common sizes (the paper used eight bag templates)
TEMPLATES: dict[str, SackShape] = {
    "cement_25kg": SackShape(0.80, 0.50, 0.12, 4.0),
    "feed_10kg": SackShape(0.50, 0.35, 0.10, 3.5),
    "rice_50kg": SackShape(0.90, 0.55, 0.16, 4.0),
    "sugar_25kg": SackShape(0.75, 0.45, 0.12, 5.0),
    "flour_10kg": SackShape(0.55, 0.35, 0.09, 4.5),
    "fertiliser_50kg": SackShape(0.95, 0.60, 0.15, 3.5),
    "salt_20kg": SackShape(0.65, 0.42, 0.11, 4.0),
    "pellets_15kg": SackShape(0.60, 0.40, 0.11, 6.0),
}


def get_template(name: str) -> SackShape:
    if name not in TEMPLATES:
        raise BagregError(
            f"unknown bag template {name!r}; choose one of {', '.join(TEMPLATES)} "
            "or give a point cloud / mesh file"
        )
    return TEMPLATES[name]


@dataclass(frozen=True)
class Deformation:
    """A smooth deformation of a sack's top surface (all lengths in metres).

    Attributes:
        fill: height scale (an under-filled sack is flatter).
        sag: drop of the ends relative to the middle along the length.
        twist: torsion about the length axis: cross-sections turn about x by an angle that
            grows linearly from the middle, this many radians at the ends.
        dents: ``(n, 4)`` rows ``(x, y, radius, depth)`` of Gaussian dents.
        wrinkle_amplitude, wrinkle_wavelength: sinusoidal wrinkles across the width.
        wrinkle_phase: their phase.
    """

    fill: float = 1.0
    sag: float = 0.0
    twist: float = 0.0
    dents: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    wrinkle_amplitude: float = 0.0
    wrinkle_wavelength: float = 0.08
    wrinkle_phase: float = 0.0

    @staticmethod
    def random(shape: SackShape, rng: np.random.Generator, strength: float = 1.0) -> Deformation:
        """A plausible random deformation; ``strength`` scales every effect (0 = none)."""
        n = int(rng.integers(0, 4))
        dents = np.stack(
            [
                rng.uniform(-0.35, 0.35, n) * shape.length,
                rng.uniform(-0.35, 0.35, n) * shape.width,
                rng.uniform(0.04, 0.10, n),
                rng.uniform(0.005, 0.02, n) * strength,
            ],
            axis=1,
        )
        return Deformation(
            fill=1.0 - strength * rng.uniform(0.0, 0.15),
            sag=strength * rng.uniform(-0.01, 0.02),
            twist=strength * rng.uniform(-0.04, 0.04),
            dents=dents,
            wrinkle_amplitude=strength * rng.uniform(0.0, 0.003),
            wrinkle_wavelength=rng.uniform(0.05, 0.12),
            wrinkle_phase=rng.uniform(0, 2 * np.pi),
        )

    def apply(self, shape: SackShape, pts: np.ndarray) -> np.ndarray:
        """Deforms bag-frame points ``(N, 3)`` of the undeformed top surface."""
        x, y, z = pts[:, 0], pts[:, 1], pts[:, 2] * self.fill
        z = z - self.sag * (2 * x / shape.length) ** 2
        for dx, dy, r, depth in self.dents:
            z = z - depth * np.exp(-((x - dx) ** 2 + (y - dy) ** 2) / (2 * r * r))
        z = z + self.wrinkle_amplitude * np.sin(
            2 * np.pi * y / self.wrinkle_wavelength + self.wrinkle_phase
        ) * (z > 0.2 * shape.height)
        a = self.twist * (2 * x / shape.length)
        c, s = np.cos(a), np.sin(a)
        return np.stack([x, c * y - s * z, s * y + c * z], axis=1)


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


def template_cloud(name: str, n: int = 4096, seed: int = 0) -> np.ndarray:
    """The template point cloud ``(n, 3)`` of a named sack (bag frame, metres)."""
    return sample_sack_top(get_template(name), n, np.random.default_rng(seed))

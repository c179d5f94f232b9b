"""Triangle-mesh primitives built in batches (numpy), materials, and the scene mesh accumulator.

Every builder takes K objects at once and returns vertices (V, 3) float64 and triangles (T, 3) int64.
"""
from dataclasses import dataclass

import numpy as np

# Materials: reflectivity range, probability a ray is lost, probability it passes on to the next surface behind
# (glass, foliage, mesh fences), and a depth jitter sigma (leaves, grass).
@dataclass(frozen=True)
class Material:
    name: str
    reflectivity: tuple
    drop: float = 0.0
    pass_prob: float = 0.0
    depth_sigma: float = 0.0


MATERIALS = (
    Material('asphalt', (0.3, 0.5)),
    Material('marking', (0.75, 1.0)),
    Material('sidewalk', (0.4, 0.6)),
    Material('terrain', (0.3, 0.6), depth_sigma=0.02),
    Material('facade', (0.3, 0.75)),
    Material('glass', (0.05, 0.3), drop=0.45, pass_prob=0.35),
    Material('vegetation', (0.35, 0.75), drop=0.05, pass_prob=0.35, depth_sigma=0.05),
    Material('car', (0.1, 0.9)),
    Material('metal', (0.4, 0.8)),
    Material('sign', (0.85, 1.0)),
    Material('concrete', (0.35, 0.6)),
    Material('fence', (0.35, 0.6), drop=0.1, pass_prob=0.65),
)
MATERIAL_ID = {m.name: i for i, m in enumerate(MATERIALS)}

_CUBE_V = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
_CUBE_F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                    [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])


def _batch(local, faces, centres, yaws):
    """(K, n, 3) local vertices, rotated about z by yaws (K,) and moved to centres (K, 3) -> flat V, F."""
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    x = c * local[..., 0] - s * local[..., 1]
    y = s * local[..., 0] + c * local[..., 1]
    verts = np.stack([x, y, local[..., 2]], axis=-1) + centres[:, None, :]
    k, n = local.shape[:2]
    tris = faces[None, :, :] + (n * np.arange(k))[:, None, None]
    return verts.reshape(-1, 3), tris.reshape(-1, 3)


def boxes(centres, sizes, yaws):
    """K oriented boxes: centres (K, 3), sizes (K, 3) along (own x, own y, z), yaws (K,) -> V (8K, 3), F (12K, 3)."""
    centres, sizes, yaws = np.atleast_2d(centres), np.atleast_2d(sizes), np.atleast_1d(yaws)
    return _batch(_CUBE_V[None] * sizes[:, None, :], _CUBE_F, centres, yaws)


def prisms(bases, radii, heights, sides=8):
    """K vertical n-sided cylinders standing on bases (K, 3) -> V, F (walls and top cap)."""
    bases, radii, heights = np.atleast_2d(bases), np.atleast_1d(radii), np.atleast_1d(heights)
    angle = 2 * np.pi * np.arange(sides) / sides
    ring = np.stack([np.cos(angle), np.sin(angle), np.zeros(sides)], axis=-1)
    local = np.concatenate([ring[None] * [1, 1, 0] * radii[:, None, None],
                            ring[None] * [1, 1, 0] * radii[:, None, None] + [0, 0, 1] * heights[:, None, None],
                            np.zeros((len(radii), 1, 3)) + [0, 0, 1] * heights[:, None, None]], axis=1)
    i = np.arange(sides)
    j = (i + 1) % sides
    faces = np.concatenate([np.stack([i, j, j + sides], 1), np.stack([i, j + sides, i + sides], 1),
                            np.stack([i + sides, j + sides, np.full(sides, 2 * sides)], 1)])
    return _batch(local, faces, bases, np.zeros(len(radii)))


def _icosphere(subdivisions=2):
    t = (1 + 5 ** 0.5) / 2
    verts = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
             [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    faces = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
             [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
             [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.asarray(v, float) / np.linalg.norm(v) for v in verts]
    for _ in range(subdivisions):
        cache, new_faces = {}, []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new_faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = new_faces
    return np.asarray(verts), np.asarray(faces)


_SPHERE_V, _SPHERE_F = _icosphere(2)


def blobs(centres, radii, rng, roughness=0.25):
    """K irregular ellipsoids (tree canopies, bushes): centres (K, 3), radii (K, 3); vertices pushed in/out at random."""
    centres, radii = np.atleast_2d(centres), np.atleast_2d(radii)
    k = len(centres)
    bump = 1.0 + roughness * rng.uniform(-1.0, 1.0, size=(k, len(_SPHERE_V), 1))
    local = _SPHERE_V[None] * radii[:, None, :] * bump
    return _batch(local, _SPHERE_F, centres, rng.uniform(0, 2 * np.pi, k))


def grid_quads(corners):
    """Quads from a (R, C, 3) vertex grid -> V (R*C, 3), F (2*(R-1)*(C-1), 3)."""
    rows, cols = corners.shape[:2]
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return corners.reshape(-1, 3), faces


class MeshBuilder:
    """Collects triangles with a material and a reflectivity per triangle; `build()` gives the arrays."""

    def __init__(self, rng):
        self.rng = rng
        self._verts, self._faces, self._material, self._refl = [], [], [], []
        self._count = 0

    def add(self, verts, faces, material, per=1, reflectivity=None):
        """Add V, F; `per` consecutive triangles share one random reflectivity (one object)."""
        if len(faces) == 0:
            return
        mat = MATERIAL_ID[material]
        if reflectivity is None:
            lo, hi = MATERIALS[mat].reflectivity
            reflectivity = np.repeat(self.rng.uniform(lo, hi, size=-(-len(faces) // per)), per)[:len(faces)]
        self._verts.append(np.asarray(verts, dtype=np.float64))
        self._faces.append(np.asarray(faces, dtype=np.int64) + self._count)
        self._material.append(np.full(len(faces), mat, dtype=np.uint8))
        self._refl.append(np.broadcast_to(np.asarray(reflectivity, dtype=np.float32), (len(faces),)))
        self._count += len(verts)

    def build(self):
        """-> vertices (V, 3) float32, triangles (T, 3) uint32, material (T,) uint8, reflectivity (T,) float32."""
        return (np.concatenate(self._verts).astype(np.float32), np.concatenate(self._faces).astype(np.uint32),
                np.concatenate(self._material), np.concatenate(self._refl).astype(np.float32))

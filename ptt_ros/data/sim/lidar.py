"""Ray casting a spinning LiDAR against a scene mesh (Open3D RaycastingScene, CPU).

Per ray: first hit, range noise, random and material dropout, returns from behind glass, foliage and mesh fences,
weak-return loss at grazing incidence and long range, intensity from reflectivity and incidence angle.
"""
import numpy as np

from ptt_ros.data.sim.mesh import MATERIALS


class LidarScanner:
    """Scans a fixed scene: `scan(pose, rng)` -> (N, 4) float32 x, y, z, intensity in the sensor frame.

    vertices (V, 3), triangles (T, 3), material (T,), reflectivity (T,) as from scene.build_scene.
    """

    def __init__(self, vertices, triangles, material, reflectivity, sensor, threads=2, beam_gain=None):
        import open3d as o3d   # here, not at the top: importing it takes 1.5 s, which `ptt sim --help` need not pay
        self._o3d = o3d
        self.sensor = sensor
        self.threads = threads
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
                                 o3d.core.Tensor(np.ascontiguousarray(triangles, dtype=np.uint32)))
        self.material = np.asarray(material)
        self.reflectivity = np.asarray(reflectivity, dtype=np.float32)
        self.drop = np.array([m.drop for m in MATERIALS], dtype=np.float32)
        self.pass_prob = np.array([m.pass_prob for m in MATERIALS], dtype=np.float32)
        self.depth_sigma = np.array([m.depth_sigma for m in MATERIALS], dtype=np.float32)
        self.sigma = np.hypot(self.depth_sigma, sensor.range_sigma).astype(np.float32)
        self._base = None
        self.beam_gain = (np.ones(sensor.beams, np.float32) if beam_gain is None else
                          np.asarray(beam_gain, np.float32))

    def _first_hits(self, rays, min_range=None):
        """Cast (K, 6) rays -> ranges (H,), primitive ids (H,), normals (H, 3), indices (H,) of rays that hit
        between min_range (default the sensor's) and max_range."""
        hit = self.scene.cast_rays(self._o3d.core.Tensor.from_numpy(rays), nthreads=self.threads)
        t_hit = hit['t_hit'].numpy()
        lo = self.sensor.min_range if min_range is None else min_range
        index = np.flatnonzero((t_hit >= lo) & (t_hit <= self.sensor.max_range))
        return (t_hit[index], hit['primitive_ids'].numpy()[index],
                np.take(hit['primitive_normals'].numpy(), index, axis=0), index)

    def directions(self, azimuth_offset=0.0):
        """(B, C, 3) float32 unit directions in the sensor frame (x forward, z up), beam-major."""
        c = self.sensor.columns
        elevation = np.radians(np.asarray(self.sensor.elevations_deg, dtype=np.float64))[:, None]
        # Velodynes spin clockwise seen from above: the firing at column k looks at azimuth -2 pi k / C.
        azimuth = azimuth_offset - 2.0 * np.pi * np.arange(c) / c
        out = np.empty((self.sensor.beams, c, 3))
        out[..., 0] = np.cos(elevation) * np.cos(azimuth)
        out[..., 1] = np.cos(elevation) * np.sin(azimuth)
        out[..., 2] = np.sin(elevation)
        return out.astype(np.float32)

    def _sweep(self, rng):
        """One sweep's ray directions in firing order (B * C, 3) float32 and the rotation (3, 3) to apply to them:
        a spinning sensor's fixed pattern at a random azimuth, a rosette's pattern from a random moment."""
        if self.sensor.pattern == 'rosette':
            return self.sensor.directions(rng.uniform(0.0, 1e4)), np.eye(3)
        if self._base is None:
            self._base = self.directions().reshape(-1, 3)
        offset = rng.uniform(0.0, 2.0 * np.pi / self.sensor.columns)
        return self._base, np.array([[np.cos(offset), -np.sin(offset), 0.0], [np.sin(offset), np.cos(offset), 0.0],
                                     [0, 0, 1]])

    def scan(self, pose, rng, next_pose=None):
        """pose (4, 4) world <- sensor at the sweep start; next_pose: pose one sweep later for motion distortion
        (points are then given in the sweep-start frame, as a raw driver would). -> (N, 4) float32."""
        sensor = self.sensor
        base, spin = self._sweep(rng)
        rays = np.empty((len(base), 6), dtype=np.float32)
        if next_pose is None:
            rays[:, :3] = pose[:3, 3]
            rays[:, 3:] = _rotate(base, pose[:3, :3] @ spin)
        else:
            rel = np.linalg.inv(pose) @ next_pose
            col_rot, col_t = _interpolate(rel, np.arange(sensor.columns) / sensor.columns)   # sweep-start frame
            local_dirs = np.einsum('cij,bcj->bci', col_rot @ spin, base.reshape(sensor.beams, -1, 3))
            local_orig = np.broadcast_to(col_t, local_dirs.shape).reshape(-1, 3)
            local_dirs = local_dirs.reshape(-1, 3)
            rays[:, :3] = _rotate(local_orig, pose[:3, :3]) + pose[:3, 3]
            rays[:, 3:] = _rotate(local_dirs, pose[:3, :3])
        r, prim, normals, index = self._first_hits(rays)
        n = len(index)
        u = rng.random((3, n), dtype=np.float32)
        # rays through glass, foliage and mesh fences: a share returns from the next surface behind
        through = np.flatnonzero(u[2] < self.pass_prob[self.material[prim]])
        if len(through):
            behind = np.take(rays, index[through], axis=0)
            step = r[through] + 0.02
            behind[:, :3] += behind[:, 3:] * step[:, None]
            r2, prim2, normals2, found = self._first_hits(behind, min_range=0.0)
            lost = np.ones(len(through), bool)
            lost[found] = False
            hit_again = through[found]
            r[hit_again] = step[found] + r2
            prim[hit_again], normals[hit_again] = prim2, normals2
            r[through[lost]] = np.inf
        r = np.where(r <= sensor.max_range, r, np.inf).astype(np.float32)
        cos_inc = np.abs(np.einsum('ij,ij->i', normals, np.take(rays[:, 3:], index, axis=0)))
        np.minimum(cos_inc, 1.0, out=cos_inc)
        mat = self.material[prim]
        refl = self.reflectivity[prim]
        shade = refl * (0.55 + 0.45 * cos_inc) * (1.0 / (1.0 + (r / 35.0) ** 3))
        signal = refl * (0.2 + 0.8 * cos_inc) * (30.0 / r) ** 2            # weak returns are lost
        keep = (u[0] >= sensor.dropout + self.drop[mat]) & (signal >= 0.02) & np.isfinite(r)
        keep &= u[1] >= 0.5 * (cos_inc < 0.03)
        r += rng.standard_normal(n, dtype=np.float32) * self.sigma[mat]
        beam = index // sensor.columns
        intensity = shade * self.beam_gain[beam] * (1.0 + 0.05 * rng.standard_normal(n, dtype=np.float32))
        out = np.empty((n, 4), dtype=np.float32)
        out[:, 3] = np.clip(np.round(intensity, 2), 0.0, 0.99)
        if next_pose is None:
            out[:, :3] = _rotate(np.take(base, index, axis=0), spin)
            out[:, :3] *= r[:, None]
        else:
            out[:, :3] = np.take(local_orig, index, axis=0) + np.take(local_dirs, index, axis=0) * r[:, None]
        return out[keep]


def _rotate(vectors, rotation):
    """(N, 3) float32 vectors rotated by (3, 3): einsum's own loop beats a BLAS call for this shape."""
    return np.einsum('ij,kj->ik', vectors, rotation.astype(np.float32))


def _interpolate(rel, frac):
    """Poses at fractions frac (C,) of the motion rel (4, 4): rotations (C, 3, 3) and translations (C, 3)."""
    from scipy.spatial.transform import Rotation
    rotvec = Rotation.from_matrix(rel[:3, :3]).as_rotvec()
    rots = Rotation.from_rotvec(frac[:, None] * rotvec[None]).as_matrix()
    return rots, frac[:, None] * rel[:3, 3][None]

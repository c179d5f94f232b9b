"""Simulated drives: a seeded route, terrain, trajectory and street scene, or an indoor scene and a walk through
it (data/sim/indoor.py), scanned by a sensor model.

`Simulator` behaves like a KittiSequence (len, scan(i), poses, times, relative_pose) without touching disk;
`simulate_sequence` writes the KITTI odometry layout.
"""
from pathlib import Path

import numpy as np

from ptt_ros.data import kitti
from ptt_ros.data.sim.indoor import KINDS, build_indoor, walk
from ptt_ros.data.sim.lidar import LidarScanner
from ptt_ros.data.sim.route import STYLE_NAMES, Terrain, make_route
from ptt_ros.data.sim.scene import build_scene
from ptt_ros.data.sim.sensors import get_sensor
from ptt_ros.data.sim.trajectory import drive
from ptt_ros.errors import UserError

START_S = 60.0
SCENES = ('street', *KINDS)


class Simulator:
    """A seeded simulated sequence of `frames` scans at the sensor rate.

    scan(i) -> (N, 4) float32 in the LiDAR frame; poses (frames, 4, 4) float64 LiDAR poses relative to frame 0;
    times (frames,) seconds. Same seed and arguments -> bit-identical scans. styles: restrict street styles
    (names in route.STYLE_NAMES); distortion: motion distortion within each sweep (raw, not de-skewed, scans);
    scene: 'street' (a drive) or an indoor kind of SCENES (a walk; route and terrain are then None).
    """

    def __init__(self, seed=7, sensor='hdl64', frames=200, styles=None, distortion=False, threads=2, scene='street'):
        if int(frames) < 1:
            raise UserError(f'frames must be at least 1, got {frames}')
        if scene not in SCENES:
            raise UserError(f'unknown scene {scene!r}; choose one of {", ".join(SCENES)}')
        if styles is not None:
            unknown = [s for s in styles if s not in STYLE_NAMES]
            if unknown:
                raise UserError(f'unknown street style {unknown[0]!r}; choose from {", ".join(STYLE_NAMES)}')
        self.seed, self.frames, self.distortion = int(seed), int(frames), bool(distortion)
        self.sensor = get_sensor(sensor)
        self.scene = scene
        self.name = f'sim-{self.sensor.name}-seed{self.seed}' if scene == 'street' else \
            f'sim-{self.sensor.name}-{scene}-seed{self.seed}'
        rate = self.sensor.rate_hz
        rngs = [np.random.default_rng([self.seed, purpose]) for purpose in range(5)]
        if scene == 'street':
            self._street(rngs, styles, rate)
        else:
            self.route = self.terrain = None
            self.mesh, path = build_indoor(rngs[0], scene)
            self.world_poses = walk(path, rngs[2], self.frames + 1, rate)
        self.scanner = LidarScanner(*self.mesh, self.sensor, threads=threads,
                                    beam_gain=rngs[4].uniform(0.85, 1.15, self.sensor.beams))
        self.poses = np.linalg.inv(self.world_poses[0]) @ self.world_poses[:self.frames]
        self.poses[0] = np.eye(4)
        self.times = np.arange(self.frames) / rate

    def _street(self, rngs, styles, rate):
        """The route, terrain, drive and street mesh."""
        self.route = make_route(rngs[0], START_S + self.frames * 20.0 / rate + 2 * self.sensor.max_range,
                                styles=styles)
        self.terrain = Terrain(rngs[1])
        self.world_poses = drive(self.route, self.terrain, rngs[2], self.frames + 1, self.sensor.mount_height,
                                 rate=rate, start_s=START_S)
        s_done = self._arc_length_reached()
        margin = self.sensor.max_range + 10.0
        self.mesh = build_scene(self.route, self.terrain, rngs[3], (START_S - margin, s_done + margin))

    def _arc_length_reached(self):
        xy = self.world_poses[:, :2, 3]
        travelled = np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()
        return START_S + travelled * 1.2 + 5.0

    def __len__(self):
        return self.frames

    def scan(self, i):
        """Scan i -> (N, 4) float32 x, y, z, intensity (LiDAR frame)."""
        if not 0 <= i < self.frames:
            raise IndexError(i)
        rng = np.random.default_rng([self.seed, 1000, i])
        nxt = self.world_poses[i + 1] if self.distortion else None
        return self.scanner.scan(self.world_poses[i], rng, next_pose=nxt)

    def scans(self, frames=None):
        """Yields (points (N, 4) float32, pose (4, 4) float64) for the first `frames` scans (default all)."""
        for i in range(self.frames if frames is None else min(int(frames), self.frames)):
            yield self.scan(i), self.poses[i]

    def relative_pose(self, i, j):
        """T_i_j (4, 4): maps scan j's points into scan i's frame."""
        return np.linalg.inv(self.poses[i]) @ self.poses[j]

    def __repr__(self):
        return f'Simulator(seed={self.seed}, sensor={self.sensor.name!r}, frames={self.frames})'


def simulate_sequence(out_dir, sensor='hdl64', frames=200, seed=7, force=False, progress=None, **kwargs):
    """Simulate and write KITTI layout to out_dir (velodyne/%06d.bin, poses.txt (cam0), calib.txt, times.txt).

    progress: optional callable wrapping the frame iterator (e.g. tqdm). Returns out_dir as a Path.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f'{out}: exists and is not a folder')
    if out.is_dir() and any(out.iterdir()) and not force:
        raise UserError(f'{out}: folder is not empty (use --force to overwrite)')
    sim = Simulator(seed=seed, sensor=sensor, frames=frames, **kwargs)
    velodyne = out / 'velodyne'
    velodyne.mkdir(parents=True, exist_ok=True)
    for old in velodyne.glob('*.bin'):
        old.unlink()
    frames_iter = range(sim.frames)
    if progress is not None:
        frames_iter = progress(frames_iter)
    for i in frames_iter:
        kitti.write_scan(velodyne / f'{i:06d}.bin', sim.scan(i))
    kitti.write_poses(out / 'poses.txt', kitti.lidar_to_cam0(sim.poses, kitti.KITTI_TR_04_10))
    kitti.write_calib(out / 'calib.txt', kitti.KITTI_TR_04_10)
    kitti.write_times(out / 'times.txt', sim.times)
    return out

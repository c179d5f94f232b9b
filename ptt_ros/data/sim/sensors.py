"""LiDAR models: spinning sensors (beam elevation tables, columns per revolution) and solid-state sensors with a
non-repetitive rosette, with the ranges and noise of real sensors.

Elevation tables follow the manufacturers' data sheets (nominal angles; per-unit calibration differs slightly).
"""
from dataclasses import dataclass

import numpy as np

from ptt_ros.errors import UserError


@dataclass(frozen=True)
class SensorModel:
    """A spinning multi-beam LiDAR.

    elevations_deg: (B,) beam elevation angles; columns: firings per revolution; ranges in metres; range_sigma:
    1-sigma range noise; dropout: random per-ray loss; mount_height: sensor height above the road.
    """
    name: str
    elevations_deg: tuple
    columns: int
    max_range: float
    min_range: float
    range_sigma: float
    dropout: float
    mount_height: float
    rate_hz: float = 10.0
    pattern = 'spinning'

    @property
    def beams(self):
        return len(self.elevations_deg)

    def directions(self, azimuth_offset=0.0):
        """Unit ray directions in the sensor frame, (B * columns, 3) float64, beam-major; x forward, z up."""
        elevation = np.radians(np.asarray(self.elevations_deg, dtype=np.float64))[:, None]
        azimuth = azimuth_offset + 2.0 * np.pi * np.arange(self.columns, dtype=np.float64)[None, :] / self.columns
        cos_el = np.cos(elevation)
        dirs = np.stack(np.broadcast_arrays(cos_el * np.cos(azimuth), cos_el * np.sin(azimuth), np.sin(elevation)),
                        axis=-1)
        return dirs.reshape(-1, 3)

    def column_of_ray(self):
        """(B * columns,) column index of each ray (the firing time within a sweep is column / columns / rate)."""
        return np.tile(np.arange(self.columns), self.beams)


@dataclass(frozen=True)
class RosetteSensor:
    """A forward-looking solid-state LiDAR whose two counter-rotating prisms draw a rosette that never repeats
    (Livox Mid-70 / Avia class): `points` returns a sweep over a circular field of view of fov_deg, densest at its
    centre. The scanner treats a sweep as one beam of `points` firings in time order."""
    name: str
    points: int
    fov_deg: float
    max_range: float
    min_range: float
    range_sigma: float
    dropout: float
    mount_height: float
    rate_hz: float = 10.0
    prism_hz: tuple = (127.3, -83.9)   # the two prisms' turns a second (an irrational ratio: no repeat)
    pattern = 'rosette'
    beams = 1

    @property
    def columns(self):
        return self.points

    def directions(self, start_s=0.0):
        """Unit ray directions (points, 3) float32 of the sweep starting at time start_s (s) in the sensor frame,
        x forward, in firing order."""
        t = start_s + np.arange(self.points) / (self.points * self.rate_hz)
        radius = np.radians(self.fov_deg) / 4
        w1, w2 = (2 * np.pi * f * t for f in self.prism_hz)
        u, v = radius * (np.cos(w1) + np.cos(w2)), radius * (np.sin(w1) + np.sin(w2))
        off_axis, around = np.hypot(u, v), np.arctan2(v, u)
        return np.stack([np.cos(off_axis), np.sin(off_axis) * np.cos(around), np.sin(off_axis) * np.sin(around)],
                        axis=1).astype(np.float32)


def _hdl64_elevations():
    # HDL-64E S2/S3: upper block +2.0 .. -8.33 deg at 1/3 deg, lower block -8.83 .. -24.33 deg at 1/2 deg.
    return tuple(np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.33, 32)]).round(4))


SENSORS = {
    # KITTI's Velodyne HDL-64E at 10 Hz: 0.1728 deg azimuth step (2083 firings), ~120 m range, < 2 cm noise.
    'hdl64': SensorModel('hdl64', _hdl64_elevations(), 2083, 120.0, 2.0, 0.015, 0.01, 1.73),
    # HDL-32E: -30.67 .. +10.67 deg at 4/3 deg, ~2170 firings at 10 Hz, 100 m.
    'hdl32': SensorModel('hdl32', tuple(np.linspace(-30.67, 10.67, 32).round(4)), 2170, 100.0, 1.0, 0.02, 0.01, 1.8),
    # VLP-16: -15 .. +15 deg at 2 deg, 0.2 deg at 10 Hz (1800 firings), 100 m, ~3 cm.
    'vlp16': SensorModel('vlp16', tuple(np.linspace(-15.0, 15.0, 16).round(4)), 1800, 100.0, 0.5, 0.03, 0.01, 1.8),
    # Ouster OS1-64 / OS1-128 (uniform beams): 45 deg vertical FOV, 1024 columns, 120 m, ~3 cm.
    'os1-64': SensorModel('os1-64', tuple(np.linspace(-22.5, 22.5, 64).round(4)), 1024, 120.0, 0.3, 0.03, 0.01, 1.8),
    'os1-128': SensorModel('os1-128', tuple(np.linspace(-22.5, 22.5, 128).round(4)), 1024, 120.0, 0.3, 0.03, 0.01,
                           1.8),
    # Ouster OS0-128: 90 deg vertical FOV, 1024 columns, 50 m (close to the dense balm_realworld scans).
    'os0-128': SensorModel('os0-128', tuple(np.linspace(-45.0, 45.0, 128).round(4)), 1024, 50.0, 0.3, 0.03, 0.01,
                           1.8),
    # Livox Mid-70: 70.4 deg circular FOV, 100,000 points a second (10,000 a sweep at 10 Hz), 90 m, ~2 cm.
    'mid70': RosetteSensor('mid70', 10000, 70.4, 90.0, 0.3, 0.02, 0.01, 1.0),
}


def get_sensor(name):
    """SensorModel by name (see SENSORS); UserError for an unknown name."""
    if isinstance(name, SensorModel):
        return name
    try:
        return SENSORS[name]
    except KeyError:
        raise UserError(f'unknown sensor {name!r}; choose one of {", ".join(SENSORS)}') from None

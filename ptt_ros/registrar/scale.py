"""The Registrar's scale: one factor on every length setting (the voxel grid, the backbone's grids, the local noise
bound and range, GICP's resolution and distances, the scoring radii, the landmark search), chosen from the scan's
own extent or fixed (preprocess.scale).

The backbone sees only point positions in units of its voxel (all-ones input, kernels in voxels), so scaling its
grids with the scene asks the same of it in a room as on a street. A scan whose extent (the median horizontal
range of its points on the default 0.3 m grid) is at least REFERENCE_EXTENT keeps scale 1, every street scan; a
smaller one takes the largest of LEVELS under its extent / REFERENCE_EXTENT. Levels, not a continuous factor, so
that a keyframe and the scans after it nearly always share one.
"""
from dataclasses import replace

from ptt_ros.registrar.config import RegistrarConfig

# 8 m: on the simulated indoor validation drives every spinning-sensor pair right and none wrong (120 pairs), and
# balm_realworld's 29 (6.7-9.6 m, at 1 or 0.71) right; at 6 m an office corridor of 6.1 m stayed at scale 1 and its
# decoder pose was accepted 3.3 m wrong (bench/indoor_sets.py --split val). The real street scans measure 15.8 m
# and more, velodyne32_pair 8.8 m.
REFERENCE_EXTENT = 8.0
LEVELS = (1.0, 0.7071, 0.5, 0.3536, 0.25)   # down to rooms ~1.5 m across; an RGB-D fragment (0.8 m) stays out
# (section, field) of each length (m) setting
LENGTHS = (('preprocess', 'voxel_size'), ('network', 'grid_scale'), ('local', 'noise_bound'), ('local', 'min_range'),
           ('local', 'patch_radius'),
           ('refine', 'resolution'), ('refine', 'prior_resolution'), ('refine', 'distances'),
           ('refine', 'prior_distances'), ('refine', 'reuse_m'), ('search', 'bev_cell'), ('scoring', 'align_radius'),
           ('scoring', 'inlier_radius'), ('scoring', 'weak_probe'), ('landmarks', 'span'), ('landmarks', 'step'),
           ('landmarks', 'apart'), ('landmarks', 'tolerance'), ('landmarks', 'reaches'))


def level(extent: float) -> float:
    """The scale of a scan whose median horizontal range on the default grid is `extent` (m)."""
    ratio = extent / REFERENCE_EXTENT
    return next((s for s in LEVELS if s <= ratio), LEVELS[-1])


def scaled(config: RegistrarConfig, scale: float) -> RegistrarConfig:
    """`config` with every LENGTHS setting multiplied by `scale` (the config itself at 1)."""
    if scale == 1.0:
        return config
    changes = {}
    for section, name in LENGTHS:
        value = getattr(getattr(config, section), name)
        changes.setdefault(section, {})[name] = (tuple(v * scale for v in value) if isinstance(value, tuple)
                                                 else value * scale)
    return replace(config, **{s: replace(getattr(config, s), **c) for s, c in changes.items()})

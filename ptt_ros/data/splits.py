"""The simulated benchmark recipe (config/splits.yaml): which sensors and seeds form train / val / test.

`load_splits(path)` -> {split: [SimSpec]}; `SimSpec.make()` builds the Simulator (scene built on demand).
"""
from dataclasses import dataclass
from pathlib import Path

import yaml

from ptt_ros.errors import UserError
from ptt_ros.paths import config_dir


@dataclass(frozen=True)
class SimSpec:
    """One simulated sequence of a split."""
    sensor: str
    seed: int
    frames: int
    styles: tuple = None
    scene: str = 'street'

    def make(self, **kwargs):
        from ptt_ros.data.sim import Simulator
        return Simulator(seed=self.seed, sensor=self.sensor, frames=self.frames,
                         styles=list(self.styles) if self.styles else None, scene=self.scene, **kwargs)


def default_splits_path():
    return config_dir() / 'splits.yaml'


def load_splits(path=None):
    """{split name: [SimSpec]} from the recipe; UserError for a malformed file or a seed in two splits."""
    from ptt_ros.data.sim.sensors import get_sensor
    path = Path(path or default_splits_path())
    try:
        recipe = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise UserError(f'{path}: cannot read the splits recipe ({err})') from None
    if not isinstance(recipe, dict) or not isinstance(recipe.get('splits'), dict):
        raise UserError(f'{path}: needs a "splits:" mapping of split name -> list of {{sensor, seeds}}')
    frames = int(recipe.get('frames', 200))
    out, owner = {}, {}
    for split, entries in recipe['splits'].items():
        specs = []
        for entry in entries or []:
            try:
                first, last = (int(v) for v in entry['seeds'])
                sensor = get_sensor(entry['sensor']).name
            except (KeyError, TypeError, ValueError):
                raise UserError(f'{path}: split {split}: each entry needs sensor and seeds: [first, last]') from None
            styles = tuple(entry['styles']) if entry.get('styles') else None
            for seed in range(first, last + 1):
                if owner.get(seed, split) != split:
                    raise UserError(f'{path}: seed {seed} is in both {owner[seed]} and {split}')
                owner[seed] = split
                specs.append(SimSpec(sensor, seed, int(entry.get('frames', frames)), styles,
                                     str(entry.get('scene', 'street'))))
        out[split] = specs
    return out


def pair_protocol(split, path=None):
    """The `pairs:` options of a split (PairDataset keyword arguments)."""
    path = Path(path or default_splits_path())
    recipe = yaml.safe_load(path.read_text())
    options = dict((recipe.get('pairs') or {}).get(split) or {})
    if 'offsets' in options:
        options['offsets'] = tuple(options['offsets'])
    return options


REAL_GAP_M = 5.0   # path left unused between a real sequence's training and validation parts


@dataclass(frozen=True)
class RealSplit:
    """The parts of one real sequence: scans train[0]..train[1] train, val[0]..val[1] validate (inclusive)."""
    name: str
    train: tuple
    val: tuple


def real_splits(path=None) -> dict:
    """{sequence name: RealSplit} from the `real:` section of the recipe."""
    path = Path(path or default_splits_path())
    recipe = yaml.safe_load(path.read_text())
    out = {}
    for name, parts in (recipe.get('real') or {}).items():
        try:
            train, val = tuple(int(v) for v in parts['train']), tuple(int(v) for v in parts['val'])
        except (KeyError, TypeError, ValueError):
            raise UserError(f'{path}: real sequence {name}: needs train: [first, last] and val: [first, last]') \
                from None
        if not (0 <= train[0] <= train[1] < val[0] <= val[1]):
            raise UserError(f'{path}: real sequence {name}: the training scans must come before the validation ones')
        out[name] = RealSplit(name, train, val)
    return out


def split_by_path(poses, gap_m=REAL_GAP_M):
    """RealSplit ranges for a sequence with poses (N, 4, 4): the last third of the scans validate, and the scans up
    to `gap_m` of path before them train. Returns (train (first, last), val (first, last))."""
    import numpy as np
    positions = np.asarray(poses)[:, :3, 3]
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
    n = len(positions)
    val_first = n - n // 3
    train_last = int(np.flatnonzero(path <= path[val_first] - gap_m).max())
    return (0, train_last), (val_first, n - 1)

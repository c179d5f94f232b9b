"""Labelled pairs (pairs.csv of a `ptt label` folder): each pair's reference T_i_j and its quality figures."""
import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ptt_ros.errors import UserError

PAIRS_FILE = 'pairs.csv'
T_COLUMNS = [f't{r}{c}' for r in range(3) for c in range(4)]
QUALITY_COLUMNS = ['inlier_ratio', 'chain_rre_deg', 'chain_rte_m', 'fwd_bwd_rre_deg', 'fwd_bwd_rte_m']
PAIR_COLUMNS = ['i', 'j', 'distance_m', *T_COLUMNS, *QUALITY_COLUMNS]


@dataclass
class LabelledPair:
    """One checked pair: T (4, 4) float64 maps scan j's points into scan i's frame (T_target_source, target i)."""
    i: int
    j: int
    T: np.ndarray
    distance: float  # m, between the chained positions
    quality: dict = field(default_factory=dict)  # QUALITY_COLUMNS -> float


def write_pairs(path, pairs):
    """[LabelledPair] -> pairs.csv (PAIR_COLUMNS)."""
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(PAIR_COLUMNS)
        for pair in pairs:
            writer.writerow([pair.i, pair.j, f'{pair.distance:.4f}',
                             *(f'{v:.9e}' for v in pair.T[:3, :].reshape(-1)),
                             *(f'{pair.quality[c]:.6g}' for c in QUALITY_COLUMNS)])


def read_pairs(folder):
    """pairs.csv of a labelled folder (or the file itself) -> [LabelledPair] in file order."""
    path = Path(folder)
    path = path / PAIRS_FILE if path.is_dir() else path
    if not path.is_file():
        raise UserError(f'{path} does not exist (label the recording with `ptt label`)')
    pairs = []
    with open(path, newline='') as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header != PAIR_COLUMNS:
            raise UserError(f'{path}: header is not {",".join(PAIR_COLUMNS[:3])},t00..t23,{",".join(QUALITY_COLUMNS)}')
        for number, row in enumerate(reader, 2):
            if not row:
                continue
            try:
                if len(row) != len(PAIR_COLUMNS):
                    raise ValueError(f'{len(row)} fields')
                values = [float(v) for v in row[2:]]
                T = np.eye(4)
                T[:3, :] = np.asarray(values[1:13]).reshape(3, 4)
                pairs.append(LabelledPair(int(row[0]), int(row[1]), T, values[0],
                                          dict(zip(QUALITY_COLUMNS, values[13:]))))
            except ValueError as err:
                raise UserError(f'{path}:{number}: not a pair row ({err})') from None
    return pairs

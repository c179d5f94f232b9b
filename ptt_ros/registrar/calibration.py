"""The calibration: a logistic model from the evidence (registrar/evidence.py) to the probability that the pose is
right (RRE < 5 deg and RTE < 2 m), fitted on real pairs the weights never trained on, one model per refinement
method, with the acceptance threshold chosen on the same pairs. It ships beside the weights as
`<weights>.calibration.json`; weights without one keep the uncalibrated confidence (the structure alignment).
"""
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ptt_ros.errors import UserError
from ptt_ros.registrar.domain import Domain
from ptt_ros.registrar.evidence import FEATURES

UNCALIBRATED_THRESHOLD = 0.25   # share of above-ground structure a pose must align when no calibration exists


@dataclass
class Calibration:
    """probability(evidence) = sigmoid(bias + coef . (x - mean) / scale) over `features`; `threshold`: the
    probability a pose needs to count as a success."""
    features: tuple
    mean: list
    scale: list
    coef: list
    bias: float
    threshold: float
    fitted_on: dict = field(default_factory=dict)   # what the fit saw: pairs, right ones, sets

    def probability(self, evidence: dict) -> float:
        x = (np.array([evidence[f] for f in self.features]) - self.mean) / self.scale
        return float(1.0 / (1.0 + np.exp(-(self.bias + x @ np.asarray(self.coef)))))

    def probabilities(self, rows) -> np.ndarray:
        """(N,) probabilities of N evidence dicts."""
        return np.array([self.probability(r) for r in rows])


class Uncalibrated(Calibration):
    """The structure alignment as the confidence, with its fixed threshold: for weights without a calibration."""

    def __init__(self):
        super().__init__(('structure',), [0.0], [1.0], [1.0], 0.0, UNCALIBRATED_THRESHOLD,
                         dict(note='uncalibrated: the confidence is the structure alignment'))

    def probability(self, evidence: dict) -> float:
        return float(evidence['structure'])


def fit(rows, right, features=FEATURES, l2=1.0, iterations=50) -> Calibration:
    """Logistic regression (Newton steps, L2 `l2` on standardised features) of right (N,) bool on the evidence
    dicts `rows` (N). The threshold is left at 0.5; choose_threshold sets it."""
    X = np.array([[r[f] for f in features] for r in rows], dtype=np.float64)
    y = np.asarray(right, dtype=np.float64)
    if len(X) < 10 or y.min() == y.max():
        raise UserError(f'calibration needs right and wrong poses among at least 10 pairs (got {len(X)} pairs, '
                        f'{int(y.sum())} right)')
    varies = X.std(0) > 1e-9                   # a feature that never changes (GICP's, without GICP) tells nothing
    features, X = tuple(f for f, v in zip(features, varies) if v), X[:, varies]
    mean, scale = X.mean(0), X.std(0)
    Z = np.hstack([np.ones((len(X), 1)), (X - mean) / scale])
    w = np.zeros(Z.shape[1])
    penalty = np.diag([0.0] + [l2] * len(features))
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-Z @ w))
        grad = Z.T @ (p - y) + penalty @ w
        hess = (Z * (p * (1 - p))[:, None]).T @ Z + penalty
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.abs(step).max() < 1e-8:
            break
    return Calibration(tuple(features), mean.tolist(), scale.tolist(), w[1:].tolist(), float(w[0]), 0.5,
                       dict(pairs=len(X), right=int(y.sum())))


def choose_threshold(probabilities: np.ndarray, right: np.ndarray, max_wrong_share=0.01, floor=0.5,
                     strict=None) -> float:
    """The lowest of `floor` and the pairs' probabilities above it at which wrong poses accepted stay within
    `max_wrong_share` of all pairs and none of the pairs marked in `strict` ((N,) bool; None: none) is accepted
    wrongly: as many right poses accepted as that allows, the threshold on a pair's own score rather than just
    above the highest wrong one. Above every probability (nothing accepted) where no such threshold exists."""
    probabilities, right = np.asarray(probabilities), np.asarray(right, dtype=bool)
    strict = np.zeros(len(right), dtype=bool) if strict is None else np.asarray(strict, dtype=bool)
    for t in np.unique(np.concatenate([[floor], probabilities[probabilities > floor]])):
        wrong = (probabilities >= t) & ~right
        if wrong.sum() <= max_wrong_share * len(right) and not (wrong & strict).any():
            return float(t)
    return float(np.nextafter(1.0, 2.0))


def calibration_path(weights) -> Path:
    """Where the calibration of the weights `weights` (.pt) lives."""
    weights = Path(weights)
    return weights.with_name(weights.stem + '.calibration.json')


def save_calibrations(path, calibrations: dict, note: str = '', domain: Domain = None):
    """{refine method: Calibration} (and the scans' domain.Domain) -> JSON at `path`."""
    data = {'note': note, 'methods': {m: asdict(c) for m, c in calibrations.items()}}
    if domain is not None:
        data['domain'] = asdict(domain)
    Path(path).write_text(json.dumps(data, indent=1) + '\n')


def load_domain(path):
    """The domain.Domain of a calibration file, None without one (or without the file)."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text()).get('domain')
        return None if data is None else Domain(float(data['min_range']), float(data.get('min_coverage', 0.0)))
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise UserError(f'{path}: not a calibration file ({err})') from None


def load_calibrations(path) -> dict:
    """{refine method: Calibration} from `path`; {} when there is no such file."""
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
        return {m: Calibration(**{**c, 'features': tuple(c['features'])}) for m, c in data['methods'].items()}
    except (ValueError, KeyError, TypeError) as err:
        raise UserError(f'{path}: not a calibration file ({err})') from None

"""Training configuration from YAML (see config/train_*.yaml); every key has a default."""
from dataclasses import dataclass, field, fields
from pathlib import Path

import yaml

from ptt_ros.errors import UserError
from ptt_ros.model import PROFILES, PTTConfig


@dataclass
class DataConfig:
    """train/val: lists of sources, each {"kitti": PATH} (a KITTI folder; with `ptt label`'s pairs.csv its labelled
    pairs) or {"sim": {"sensor": .., "seeds": [..], "frames": .., "scene": ..}}, with optional "weight" (share of
    the sampling), "at_scale" (pairs in the units of the Registrar's scale for them) and, for KITTI folders,
    "scans": [first, last] (the part of the sequence to use)."""
    train: list = field(default_factory=list)
    val: list = field(default_factory=list)
    cache_dir: str = 'runs/data'          # where simulated sequences are generated (once)
    min_offset: int = 1                   # frames between source and target
    max_offset: int = 12
    global_prob: float = 0.5              # share of pairs whose source gets a large random rigid motion
    yaw_deg: float = 180.0
    tilt_deg: float = 5.0
    translation_m: float = 10.0
    small_yaw_deg: float = 10.0           # yaw jitter of the other pairs
    pair_yaw_deg: float = 180.0           # both scans turned together about the up axis (0: keep the vehicle frame)
    prealign_prob: float = 0.0            # share of pairs (of the non-global ones) whose source is first moved by
    #                                       the ground truth and a small error: what a refinement step sees
    prealign_m: float = 1.0               # that error: translation up to this (m), yaw up to prealign_deg
    prealign_deg: float = 3.0
    jitter_m: float = 0.01
    dropout: float = 0.2                  # max share of points dropped per scan
    range_cut_prob: float = 0.0           # share of scans cut at a range uniform in range_cut_m (sensor frame)
    range_cut_m: tuple = (30.0, 80.0)
    val_offset: int = 10
    val_pairs: int = 24


@dataclass
class TrainConfig:
    name: str = 'ptt'
    out_dir: str = 'runs/ptt'
    model_profile: str = 'cpu'
    model: dict = field(default_factory=dict)   # overrides of the profile's fields
    init_weights: str = ''                # warm start (new runs only): copy the tensors whose name and shape match
    hold_weights: str = ''                # a frozen teacher: the trained backbone's local_stages features of each
    #                                       target are held to the teacher's (data.pair_yaw_deg 0 keeps the targets
    #                                       in their sensor's heading, where the teacher's match)
    lambda_hold: float = 0.0              # weight of that term (mean cosine distance over points and stages)
    train_only: str = ''                  # '' trains the whole network; 'fine': the fine matcher alone (model.fine
    #                                       must be on; every other tensor stays as init_weights left it)
    data: DataConfig = field(default_factory=DataConfig)
    steps: int = 100000
    lr: float = 1e-4
    weight_decay: float = 1e-4
    halve_every: int = 20000              # halve the learning rate every this many steps
    grad_clip: float = 5.0
    checkpoint_minutes: float = 5.0
    val_every: int = 1000
    keep_exports: bool = False            # also keep every validation export as out_dir/exports/step<N>.pt
    log_every: int = 20
    workers: int = 1
    threads: int = 2
    seed: int = 0
    device: str = 'cpu'

    def model_config(self) -> PTTConfig:
        if self.model_profile not in PROFILES:
            raise UserError(f'unknown model profile {self.model_profile!r}: {sorted(PROFILES)}')
        base = PROFILES[self.model_profile]().to_dict()
        for key, value in self.model.items():
            if key == 'backbone':
                base['backbone'].update(value)
            else:
                base[key] = value
        try:
            return PTTConfig.from_dict(base)
        except (TypeError, ValueError) as err:
            raise UserError(f'model overrides: {err}') from None


def _build(cls, values: dict, where: str):
    known = {f.name: f for f in fields(cls)}
    unknown = set(values) - set(known)
    if unknown:
        raise UserError(f'{where}: unknown keys {sorted(unknown)} (known: {sorted(known)})')
    return cls(**values)


def load_train_config(path) -> TrainConfig:
    path = Path(path)
    if not path.is_file():
        raise UserError(f'training config {path} does not exist')
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise UserError(f'{path}: not valid YAML ({str(err).splitlines()[0]})') from None
    if not isinstance(raw, dict):
        raise UserError(f'{path}: expected a mapping at the top level')
    data = _build(DataConfig, raw.pop('data', {}) or {}, f'{path}: data')
    cfg = _build(TrainConfig, raw, str(path))
    cfg.data = data
    if not data.train:
        raise UserError(f'{path}: data.train lists no sequences')
    cfg.model_config()  # validate early
    return cfg

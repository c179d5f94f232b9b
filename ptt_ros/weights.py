"""Shipped weights: `<name>.pt` (a plain state dict) beside `<name>.json` (model config + sha256 of the .pt).

Loading checks the sha256 and uses `torch.load(..., weights_only=True)`: data is never evaluated as code.
"""
import hashlib
import json
from pathlib import Path

import torch

from ptt_ros.errors import UserError
from ptt_ros.model import PointTreeTransformer, PTTConfig
from ptt_ros.paths import weights_dir

DEFAULT_WEIGHTS = 'ptt_attention.pt'


def sha256_of(path) -> str:
    digest = hashlib.sha256()
    with open(path, 'rb') as handle:
        for block in iter(lambda: handle.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()


def default_weights_path() -> Path:
    return weights_dir() / DEFAULT_WEIGHTS


def save_weights(model: PointTreeTransformer, path, extra: dict = None) -> dict:
    """Writes the state dict to `path` and its card (config, sha256, extra facts) to path.with_suffix('.json')."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    torch.save(state, path)
    card = dict(config=model.cfg.to_dict(), sha256=sha256_of(path), parameters=model.parameter_count())
    card.update(extra or {})
    path.with_suffix('.json').write_text(json.dumps(card, indent=2) + '\n')
    return card


def load_weights(path=None, device='cpu') -> PointTreeTransformer:
    """Builds the network from `<name>.json` and loads `<name>.pt`, verifying its sha256."""
    path = Path(path) if path else default_weights_path()
    if not path.is_file():
        raise UserError(f'weights file {path} does not exist')
    card_path = path.with_suffix('.json')
    if not card_path.is_file():
        raise UserError(f'weights file {path} has no card {card_path.name} (model config and sha256)')
    try:
        card = json.loads(card_path.read_text())
        cfg = PTTConfig.from_dict(card['config'])
    except (ValueError, KeyError, TypeError) as err:
        raise UserError(f'{card_path}: not a valid weights card ({err})') from None
    expected = card.get('sha256')
    actual = sha256_of(path)
    if expected != actual:
        raise UserError(f'{path}: sha256 {actual[:12]}... does not match its card ({str(expected)[:12]}...)')
    try:
        state = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as err:  # pickle errors of every kind: report, never execute
        raise UserError(f'{path}: not a loadable state dict ({type(err).__name__}: {err})') from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise UserError(f'{path}: not a state dict (a mapping of parameter names to tensors)')
    model = PointTreeTransformer(cfg)
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise UserError(f'{path}: state dict does not fit the config: missing {missing[:3]}, '
                        f'unexpected {unexpected[:3]}')
    return model.to(device).eval()


def average_weights(paths) -> PointTreeTransformer:
    """The element-wise mean of several weights files of one model config (stochastic weight averaging: exports
    of one run at different steps). Every file is loaded and checked as load_weights does."""
    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise UserError('averaging needs at least two weights files')
    models = [load_weights(p) for p in paths]
    # the loss weights only shape training (a fine-tune may change them); everything else must agree
    network = lambda m: {k: v for k, v in m.cfg.to_dict().items() if not k.startswith('lambda_')}  # noqa: E731
    for path, model in zip(paths[1:], models[1:]):
        if network(model) != network(models[0]):
            raise UserError(f'{path}: a different model config from {paths[0]}; only exports of one model average')
    states = [m.state_dict() for m in models]
    mean = {k: sum(s[k].double() for s in states).div(len(states)).to(v.dtype) for k, v in states[0].items()}
    models[0].load_state_dict(mean)
    return models[0]

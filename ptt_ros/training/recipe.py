"""The training recipe: the stages that make a weights file, in order, in one YAML file (config/train.yaml).

Each stage is a training config (config/train_*.yaml) run for a number of steps, warm-started from an earlier
stage's weights (`init`) and, for a teacher term, held to another's (`hold`); its weights are the mean of its exports
at the `average` steps (`ptt average`), or the model at its last step. A stage whose weights file exists is done;
an interrupted one resumes from its checkpoint, so `ptt train --config config/train.yaml` continues where it
stopped.
"""
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ptt_ros.errors import UserError
from ptt_ros.training.config import load_train_config


@dataclass
class Stage:
    name: str
    config: str
    steps: int
    init: str = ''        # an earlier stage's name (its weights) or a weights file; '' keeps the config's own
    hold: str = ''        # the same for the config's hold_weights
    average: list = field(default_factory=list)   # export steps to average; [] takes the last step's model


@dataclass
class Recipe:
    out_dir: Path
    stages: list

    def weights_of(self, name: str) -> Path:
        return self.out_dir / f'{name}.pt'


def is_recipe(path) -> bool:
    """Whether a training YAML is a recipe (it lists `stages`)."""
    try:
        raw = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError):
        return False
    return isinstance(raw, dict) and 'stages' in raw


def load_recipe(path) -> Recipe:
    path = Path(path)
    raw = yaml.safe_load(path.read_text()) or {}
    unknown = set(raw) - {'out_dir', 'stages'}
    if unknown:
        raise UserError(f'{path}: unknown recipe keys {sorted(unknown)} (known: out_dir, stages)')
    stages, names = [], set()
    for k, entry in enumerate(raw.get('stages') or []):
        try:
            stage = Stage(**entry)
            stage.steps, stage.average = int(stage.steps), [int(s) for s in stage.average]
        except (TypeError, ValueError) as err:
            raise UserError(f'{path}: stage {k + 1}: {err}') from None
        for ref in (stage.init, stage.hold):
            if ref and ref not in names and not ref.endswith('.pt'):
                raise UserError(f'{path}: stage {stage.name!r}: {ref!r} is neither an earlier stage nor a .pt file')
        cfg = load_train_config(stage.config)
        bad = [s for s in stage.average if s > stage.steps or not cfg.val_every or s % cfg.val_every]
        if bad:
            raise UserError(f'{path}: stage {stage.name!r}: average step {bad[0]} is not an export of its run '
                            f'(a multiple of val_every {cfg.val_every} up to {stage.steps})')
        stages.append(stage)
        names.add(stage.name)
    if not stages:
        raise UserError(f'{path}: the recipe lists no stages')
    return Recipe(Path(raw.get('out_dir', 'runs/recipe')), stages)


def run_recipe(recipe: Recipe, device=None, max_minutes=None) -> bool:
    """Runs every stage not yet done, in order, for at most max_minutes in all. Returns whether the recipe finished
    (False: stopped by a signal or max_minutes, to be resumed by running it again)."""
    from ptt_ros.training.trainer import Trainer
    from ptt_ros.weights import average_weights, load_weights, save_weights
    recipe.out_dir.mkdir(parents=True, exist_ok=True)
    resolve = lambda ref: str(recipe.weights_of(ref)) if ref and not ref.endswith('.pt') else ref  # noqa: E731
    started = time.monotonic()
    for stage in recipe.stages:
        done = recipe.weights_of(stage.name)
        if done.is_file():
            print(f'stage {stage.name}: done ({done})')
            continue
        cfg = load_train_config(stage.config)
        cfg.out_dir, cfg.steps = str(recipe.out_dir / stage.name), stage.steps
        cfg.keep_exports = cfg.keep_exports or bool(stage.average)
        if stage.init:
            cfg.init_weights = resolve(stage.init)
        if stage.hold:
            cfg.hold_weights = resolve(stage.hold)
        if device:
            cfg.device = device
        trainer = Trainer(cfg, resume=True)
        print(f'stage {stage.name}: {stage.config} from step {trainer.step} to {stage.steps}')
        left = None if max_minutes is None else max(max_minutes - (time.monotonic() - started) / 60, 1e-6)
        trainer.run(max_minutes=left)
        if trainer.step < stage.steps:
            print(f'stage {stage.name}: stopped at step {trainer.step}; run the recipe again to resume')
            return False
        card = dict(recipe_stage=stage.name, training_config=stage.config, steps=stage.steps)
        if stage.average:
            exports = [Path(cfg.out_dir) / 'exports' / f'step{s}.pt' for s in stage.average]
            model = average_weights(exports) if len(exports) > 1 else load_weights(exports[0])
            save_weights(model, done, dict(card, averaged_steps=list(stage.average)))
        else:
            save_weights(trainer.model, done, card)
        print(f'stage {stage.name}: {done}')
    print(f'recipe done: {recipe.weights_of(recipe.stages[-1].name)}')
    return True

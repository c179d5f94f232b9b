"""The resumable training loop: AdamW with a halving schedule, wall-clock and signal checkpoints, CSV log,
periodic validation, optional DDP (torchrun; gloo on CPU, NCCL on CUDA)."""
import csv
import os
import random
import signal
import time
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from ptt_ros.errors import UserError
from ptt_ros.model import PointTreeTransformer
from ptt_ros.model import losses as model_losses
from ptt_ros.model.device import resolve_device
from ptt_ros.training.config import TrainConfig
from ptt_ros.training.data import TrainPairs, resolve_sources
from ptt_ros.training.validation import validate
from ptt_ros.weights import load_weights, save_weights

LOG_FIELDS = ['step', 'wall_s', 'lr', 'loss', 'overlap', 'corr', 'feat', 'overlap_ratio', 'steps_per_s', 'match',
              'local', 'hold', 'attention']
FINE_LOG_FIELDS = ['step', 'wall_s', 'lr', 'loss', 'fine_corr', 'fine_pose', 'fine_conf', 'steps_per_s']
TRAIN_ONLY = ('', 'fine', 'attention')   # attention: the encoder and decoder, the backbone frozen


def _rng_state():
    return dict(torch=torch.get_rng_state(), numpy=np.random.get_state()[1].tolist(),
                numpy_pos=int(np.random.get_state()[2]), python=list(random.getstate()[1]))


def _set_rng_state(state):
    torch.set_rng_state(state['torch'])
    np.random.set_state(('MT19937', np.array(state['numpy'], dtype=np.uint32), state['numpy_pos']))
    random.setstate((3, tuple(state['python']), None))


class Trainer:
    def __init__(self, cfg: TrainConfig, resume: bool = False):
        self.cfg = cfg
        self.distributed = int(os.environ.get('WORLD_SIZE', '1')) > 1
        self.rank, self.world = 0, 1
        self.device = resolve_device(cfg.device)
        if self.distributed:
            backend = 'nccl' if self.device.type == 'cuda' else 'gloo'
            dist.init_process_group(backend)
            self.rank, self.world = dist.get_rank(), dist.get_world_size()
            if self.device.type == 'cuda':
                self.device = torch.device('cuda', int(os.environ.get('LOCAL_RANK', 0)))
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.out = Path(cfg.out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.model_cfg = cfg.model_config()
        self.model = PointTreeTransformer(self.model_cfg).to(self.device)
        if cfg.train_only not in TRAIN_ONLY:
            raise UserError(f"train_only must be one of {TRAIN_ONLY}, got {cfg.train_only!r}")
        self.fine_only = cfg.train_only == 'fine'
        if self.fine_only and self.model.fine is None:
            raise UserError("train_only: fine needs the fine matcher (model: {fine: true})")
        self.attention_only = cfg.train_only == 'attention'
        self.model.requires_grad_(False)
        if self.fine_only:
            self.model.fine.requires_grad_(True)
        elif self.attention_only:
            self.model.encoder.requires_grad_(True)
            self.model.decoder.requires_grad_(True)
            self.model.feat_proj.requires_grad_(True)
            if hasattr(self.model, 'match_lift'):
                self.model.match_lift.requires_grad_(True)
        else:
            self.model.requires_grad_(True)
        self.net = self.model
        if self.distributed:
            self.net = torch.nn.parallel.DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == 'cuda' else None)
        self.trained_parameters = [p for p in self.model.parameters() if p.requires_grad]
        self.optimizer = torch.optim.AdamW(self.trained_parameters, lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.StepLR(self.optimizer, step_size=cfg.halve_every, gamma=0.5)
        self.step = 0
        self.wall = 0.0
        self.best = None
        self.stop_requested = False
        self.checkpoint_path = self.out / 'checkpoint.pt'
        if resume and self.checkpoint_path.is_file():
            self._load_checkpoint()
        elif cfg.init_weights:
            self._warm_start(cfg.init_weights)
        self.teacher = self._teacher()
        self.train_sources = resolve_sources(cfg.data.train, cfg.data.cache_dir)
        self.val_sources = resolve_sources(cfg.data.val, cfg.data.cache_dir) if cfg.data.val else []

    # ---- checkpoints -------------------------------------------------------------------------------------
    def _save_checkpoint(self):
        if self.rank != 0:
            return
        state = dict(model=self.model.state_dict(), optimizer=self.optimizer.state_dict(),
                     scheduler=self.scheduler.state_dict(), step=self.step, wall=self.wall, rng=_rng_state(),
                     best=self.best, model_config=self.model_cfg.to_dict())
        tmp = self.checkpoint_path.with_suffix('.tmp')
        torch.save(state, tmp)
        os.replace(tmp, self.checkpoint_path)

    def _load_checkpoint(self):
        state = torch.load(self.checkpoint_path, map_location='cpu', weights_only=True)
        self.model.load_state_dict(state['model'])
        self.optimizer.load_state_dict(state['optimizer'])
        self.scheduler.load_state_dict(state['scheduler'])
        self.step, self.wall, self.best = state['step'], state['wall'], state.get('best')
        _set_rng_state(state['rng'])
        # the config's schedule wins over the checkpoint's, so lr / halve_every can be changed between runs
        self.scheduler.base_lrs = [self.cfg.lr for _ in self.optimizer.param_groups]
        self.scheduler.step_size = self.cfg.halve_every
        for group in self.optimizer.param_groups:
            group['initial_lr'] = self.cfg.lr
            group['lr'] = self.cfg.lr * 0.5 ** (self.step // self.cfg.halve_every)

    def _warm_start(self, path):
        """Copies from a weights file or a training checkpoint every tensor whose name and shape match."""
        path = Path(path)
        if not path.is_file():
            raise UserError(f'init_weights: no such file: {path}')
        state = torch.load(path, map_location='cpu', weights_only=True)
        state = state.get('model', state)
        own = self.model.state_dict()
        copied = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
        self.model.load_state_dict(copied, strict=False)
        if self.rank == 0:
            print(f'init_weights {path}: copied {len(copied)} of {len(own)} tensors; new: '
                  f'{sorted(set(own) - set(copied))}')

    def _teacher(self):
        """The frozen backbone of hold_weights (None without lambda_hold): all the hold term runs."""
        if self.cfg.lambda_hold <= 0:
            return None
        if self.fine_only:
            raise UserError('lambda_hold holds the backbone, which train_only: fine does not train')
        if self.model_cfg.lambda_local <= 0:
            raise UserError('lambda_hold holds the local_stages features: it needs model.lambda_local > 0')
        if not self.cfg.hold_weights:
            raise UserError('lambda_hold > 0 needs hold_weights (the teacher weights file)')
        return load_weights(self.cfg.hold_weights, device=self.device).backbone.requires_grad_(False)

    def _hold(self, out, tgt) -> torch.Tensor:
        """The hold term on the target's local_stages features."""
        with torch.no_grad():
            features = self.teacher.stage_features(tgt.pyramid)
        return sum(model_losses.hold_loss(f, features[s])
                   for s, f in zip(self.model_cfg.local_stages, out['tgt_local']))

    def _on_signal(self, signum, frame):
        self.stop_requested = True

    # ---- validation --------------------------------------------------------------------------------------
    def validate(self) -> dict:
        """The validation figures of the model now (training/validation.py), on the validation sources."""
        real_train = [s for s in self.train_sources if s.pairs is not None]
        mode = 'fine' if self.fine_only else 'attention' if self.attention_only else ''
        return validate(self.model, self.model_cfg, self.cfg.data, self.val_sources, real_train, self.device, mode)

    # ---- loop --------------------------------------------------------------------------------------------
    def run(self, max_steps=None, max_minutes=None):
        cfg = self.cfg
        end = min(cfg.steps, self.step + max_steps) if max_steps else cfg.steps
        dataset = TrainPairs(self.train_sources, cfg.data, self.model_cfg, seed=cfg.seed)
        indices = range(self.step * self.world + self.rank, end * self.world, self.world)
        loader = torch.utils.data.DataLoader(dataset, batch_size=None, sampler=indices, num_workers=cfg.workers,
                                             persistent_workers=False, prefetch_factor=2 if cfg.workers else None,
                                             worker_init_fn=_ignore_stop_signals)
        old_handlers = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        log_path = self.out / 'log.csv'
        new_log = not log_path.is_file() or log_path.stat().st_size == 0
        fields = FINE_LOG_FIELDS if self.fine_only else LOG_FIELDS
        if not new_log:   # a resumed run keeps its log's columns (one started before a column was added too)
            with open(log_path, newline='') as existing:
                fields = next(csv.reader(existing), None) or LOG_FIELDS
        log_file = open(log_path, 'a', newline='')
        log = csv.DictWriter(log_file, fieldnames=fields, extrasaction='ignore')
        if new_log and self.rank == 0:
            log.writeheader()
        progress = None
        if self.rank == 0:
            from tqdm import tqdm
            progress = tqdm(total=end, initial=self.step, desc=cfg.name, dynamic_ncols=True, mininterval=5)
        last_ckpt = time.monotonic()
        started = time.monotonic()
        window = []
        running = {}
        self.model.train()
        if self.rank == 0 and cfg.val_every and self.step == 0:   # the starting point, for what training changes
            self._validate_and_export(export=False)
        try:
            for src, tgt, T, _ in loader:
                t0 = time.monotonic()
                src, tgt = src.to(self.device), tgt.to(self.device)
                if self.fine_only:
                    losses = self.model.fine_loss(src, tgt, T.to(self.device))
                else:
                    feats = (None, None)
                    if self.attention_only:   # the frozen backbone runs without a graph
                        with torch.no_grad():
                            feats = (self.model.embed(src), self.model.embed(tgt))
                    out = self.net(src, tgt, *feats)
                    losses = self.model.loss(out, src, tgt, T.to(self.device))
                    if self.teacher is not None:
                        losses['hold'] = self._hold(out, tgt)
                        losses['loss'] = losses['loss'] + self.cfg.lambda_hold * losses['hold']
                self.optimizer.zero_grad(set_to_none=True)
                losses['loss'].backward()
                torch.nn.utils.clip_grad_norm_(self.trained_parameters, cfg.grad_clip)
                self.optimizer.step()
                self.scheduler.step()
                self.step += 1
                dt = time.monotonic() - t0
                window.append(dt)
                for k, v in losses.items():
                    running[k] = running.get(k, 0.0) + float(v.detach())
                if progress is not None:
                    progress.update(1)
                if self.rank == 0 and self.step % cfg.log_every == 0:
                    n = len(window)
                    row = {k: v / n for k, v in running.items()}
                    elapsed = time.monotonic() - started
                    row.update(step=self.step, wall_s=round(self.wall + elapsed, 1),
                               lr=self.scheduler.get_last_lr()[0], steps_per_s=n / max(sum(window), 1e-9))
                    log.writerow(row)
                    log_file.flush()
                    corr = row.get('fine_corr' if self.fine_only else 'corr', 0.0)
                    progress.set_postfix(loss=f"{row['loss']:.3f}", corr=f"{corr:.2f}",
                                         it_s=f"{row['steps_per_s']:.2f}")
                    window, running = [], {}
                if self.rank == 0 and cfg.val_every and self.step % cfg.val_every == 0:
                    self._validate_and_export()
                minutes = (time.monotonic() - started) / 60
                due = time.monotonic() - last_ckpt > cfg.checkpoint_minutes * 60
                if self.stop_requested or due or (max_minutes and minutes > max_minutes):
                    self.wall += time.monotonic() - started
                    started = time.monotonic()
                    self._save_checkpoint()
                    last_ckpt = time.monotonic()
                    if self.stop_requested or (max_minutes and minutes > max_minutes):
                        break
        finally:
            self.wall += time.monotonic() - started
            self._save_checkpoint()
            log_file.close()
            if progress is not None:
                progress.close()
            for s, h in old_handlers.items():
                signal.signal(s, h)
            if self.distributed:
                dist.destroy_process_group()
        return self.step

    def _validate_and_export(self, export=True):
        metrics = self.validate()
        line = ' '.join(f'{k}={v:.3f}' if isinstance(v, float) else f'{k}={v}' for k, v in metrics.items())
        with open(self.out / 'val.log', 'a') as handle:
            handle.write(f'step={self.step} wall_s={self.wall:.0f} {line}\n')
        if not export:
            return
        def rr(prefix):   # plain and moved pairs' RR of one hypothesis, None counted 0
            return (metrics.get(f'{prefix}odom_RR') or 0) + (metrics.get(f'{prefix}global_RR') or 0)

        if self.fine_only:
            score = -metrics.get('fine_after_RTE_mean', 0.0)
        elif self.attention_only and self.model_cfg.lambda_attention == 0:   # the overlap scores alone trained
            score = metrics.get('val_overlap_auc', 0.0)
        elif self.attention_only:   # what the attention hypothesis registers, its inlier ratio breaking ties
            score = rr('val_attention_local_') + metrics.get('val_attention_inlier_ratio', 0.0)
        elif self.model_cfg.lambda_local > 0:   # the runtime's core hypothesis chooses the checkpoint
            score = rr('val_local_')
            if self.model_cfg.lambda_attention > 0:   # trained jointly: the attention hypothesis counts as much
                score += rr('val_attention_local_')
        else:
            score = rr('')
        card = dict(step=self.step, validation=metrics)
        save_weights(self.model, self.out / 'last.pt', extra=card)
        if self.cfg.keep_exports:   # material for `ptt average`
            save_weights(self.model, self.out / 'exports' / f'step{self.step}.pt', extra=card)
        if self.best is None or score >= self.best:
            self.best = score
            save_weights(self.model, self.out / 'best.pt', extra=card)


def _ignore_stop_signals(_worker_id):
    """A data-loader worker's start: SIGINT and SIGTERM sent to the whole process group (Ctrl-C, `pkill -f`) are the
    trainer's to handle; it saves a checkpoint and then ends its workers itself."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)

"""The Point Tree Transformer: KPConv backbone -> tree encoder -> decoder -> weighted Procrustes."""
import copy
from dataclasses import dataclass, replace

import numpy as np
import torch
from pykdtree.kdtree import KDTree
from torch import nn

import ptt_ros.model.losses as losses
from ptt_ros.model.config import PTTConfig
from ptt_ros.model.decoder import Decoder
from ptt_ros.model.encoder import TreeEncoder
from ptt_ros.model.fine import FineMatcher
from ptt_ros.model.kpconv import KPConvBackbone
from ptt_ros.model.procrustes import apply_transform, weighted_procrustes
from ptt_ros.model.pyramid import Pyramid, build_pyramid, grid_subsample, stage_weights
from ptt_ros.model.tree import Tree, build_tree


@dataclass
class ScanInput:
    """Everything computed outside autograd for one scan: the backbone pyramid, the tree over its superpoints,
    and `dense_of_first` (N_0,): the tree's dense node holding each first-stage point."""
    pyramid: Pyramid
    tree: Tree
    dense_of_first: torch.Tensor

    @property
    def xyz(self) -> torch.Tensor:
        """Superpoints in tree order (M, 3)."""
        return self.tree.coords[-1]

    @property
    def first_points(self) -> torch.Tensor:
        """First-stage points (N_0, 3)."""
        return self.pyramid.points[0]

    @property
    def first_stage(self) -> 'FirstStage':
        return FirstStage(self.pyramid.points[0], self.pyramid.conv_nbr[0], self.pyramid.conv_w[0])

    def to(self, device) -> 'ScanInput':
        return ScanInput(self.pyramid.to(device), self.tree.to(device), self.dense_of_first.to(device))


@dataclass
class FirstStage:
    """What the fine matcher needs of a scan: the first-stage points (N_0, 3), their convolution neighbours
    conv_nbr (N_0, K) and kernel influences conv_w (N_0, K, P) (Pyramid's stage 0)."""
    points: torch.Tensor
    conv_nbr: torch.Tensor
    conv_w: torch.Tensor

    def to(self, device) -> 'FirstStage':
        return FirstStage(self.points.to(device), self.conv_nbr.to(device), self.conv_w.to(device))


def first_grid(points: np.ndarray, cfg: PTTConfig, seed: int = 0) -> np.ndarray:
    """points (N, >=3) float, finite -> (N_0, 3) float32: the first voxel grid, capped at cfg.max_points (a seeded
    random subset)."""
    xyz = np.ascontiguousarray(np.asarray(points)[:, :3], dtype=np.float32)
    first, _ = grid_subsample(xyz, cfg.backbone.first_voxel)
    if len(first) > cfg.max_points:
        keep = np.random.default_rng(seed).choice(len(first), cfg.max_points, replace=False)
        first = first[np.sort(keep)]
    if len(first) < 8:
        raise ValueError(f'too few points after the {cfg.backbone.first_voxel} m voxel grid: {len(first)}')
    return first


def first_stage_on(first: torch.Tensor, cfg: PTTConfig) -> FirstStage:
    """The FirstStage of points already on the first grid (N_0, 3), on their device."""
    pts = first.cpu().numpy()
    nbr, w = stage_weights(pts, pts, cfg.backbone.first_voxel, cfg.backbone)
    return FirstStage(first, nbr.to(first.device), w.to(first.device))


def prepare_first_stage(points: np.ndarray, cfg: PTTConfig, seed: int = 0) -> FirstStage:
    """The first stage alone of prepare_scan(points) (the same points and neighbourhoods), on the CPU: the
    Registrar's fine matcher needs no more of the source moved by the coarse pose."""
    return first_stage_on(torch.from_numpy(first_grid(points, cfg, seed)), cfg)


def prepare_scan(points: np.ndarray, cfg: PTTConfig, seed: int = 0, threads: int = 1) -> ScanInput:
    """points (N, >=3) float, finite -> ScanInput on the CPU: first voxel grid, cap of cfg.max_points (a seeded
    random subset), backbone pyramid (on `threads` threads), tree. Needs only the config, so data loaders run it in
    workers."""
    first = first_grid(points, cfg, seed)
    pyr = build_pyramid(first, cfg.backbone, threads)
    tree = build_tree(pyr.points[-1].numpy(), cfg.tree_voxel_scale * cfg.m, cfg.tree_layers, cfg.group_factor,
                      dense_voxel=cfg.m)
    owner = torch.arange(len(first))
    for cell in pyr.cell[1:]:
        owner = cell[owner]
    rank = torch.empty_like(tree.order)
    rank[tree.order] = torch.arange(len(tree.order))
    return ScanInput(pyr, tree, rank[owner])


def at_grid(model: 'PointTreeTransformer', scale: float) -> 'PointTreeTransformer':
    """The model with its backbone's grids at `scale` times the first voxel it was trained on: the same
    parameters under a copied config (the model itself when the grid is already that). The fine matcher keeps its
    trained search radius."""
    trained = getattr(model, 'trained_first_voxel', model.cfg.backbone.first_voxel)
    voxel = trained * scale
    if voxel == model.cfg.backbone.first_voxel:
        return model
    scaled = copy.copy(model)   # shares the parameters and submodules
    scaled.cfg = replace(model.cfg, backbone=replace(model.cfg.backbone, first_voxel=voxel))
    scaled.trained_first_voxel = trained
    return scaled


class PointTreeTransformer(nn.Module):
    def __init__(self, cfg: PTTConfig = None):
        super().__init__()
        self.cfg = cfg or PTTConfig()
        c = self.cfg
        if c.attention not in ('pta', 'full', 'standard'):
            raise ValueError(f'unknown attention {c.attention!r} (pta, full, standard)')
        if c.attention_match not in ('output', 'residual', 'stage'):
            raise ValueError(f'unknown attention_match {c.attention_match!r} (output, residual, stage)')
        self.backbone = KPConvBackbone(c.backbone, c.d_model)
        self.encoder = TreeEncoder(c.d_model, c.num_heads, c.num_layers, c.top_s, c.ffn_factor, c.attention,
                                   c.positional, unit=c.m)
        self.decoder = Decoder(c.d_model, c.coord_scale, c.decoder)
        self.feat_proj = nn.Parameter(torch.eye(c.d_model))   # W_f of the InfoNCE loss
        if c.attention_match == 'stage':   # the encoder's output into the last stage's features
            self.match_lift = nn.Linear(c.d_model, c.backbone.widths[-1], bias=False)
            nn.init.zeros_(self.match_lift.weight)
        self.fine = (FineMatcher(c.backbone.widths[0], c.backbone.kernel_points, c.fine_dim, c.fine_neighbors,
                                 c.fine_search_radius, c.fine_max_points) if c.fine else None)

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.parameters())

    # ---- outside autograd -------------------------------------------------------------------------------
    def prepare(self, points: np.ndarray, seed: int = 0) -> 'ScanInput':
        return prepare_scan(points, self.cfg, seed)

    # ---- network ---------------------------------------------------------------------------------------
    def embed(self, scan: ScanInput) -> torch.Tensor:
        """Backbone features of the superpoints in tree order: (M, D). Cache them per scan in odometry."""
        return self.backbone(scan.pyramid)[scan.tree.order]

    def embed_with_first(self, scan: ScanInput):
        """embed() and the backbone's first-stage features (N_0, widths[0]), which the fine matcher needs."""
        feats, first, _ = self.embed_stages(scan)
        return feats, first

    def embed_stages(self, scan: ScanInput, stages=()):
        """(embed() (M, D), first-stage features (N_0, widths[0]), [the features of each backbone stage s of
        `stages` (N_s, widths[s]) on pyramid.points[s]]): one backbone run."""
        features = self.backbone.stage_features(scan.pyramid)
        feats = self.backbone.project(features[-1])[scan.tree.order]
        return feats, features[0], [features[s] for s in stages]

    def last_stage(self, scan: ScanInput) -> torch.Tensor:
        """The last backbone stage's features of the superpoints in tree order, before the projection: (M, C)."""
        return self.backbone.stage_features(scan.pyramid)[-1][scan.tree.order]

    def forward(self, src: ScanInput, tgt: ScanInput, src_feats=None, tgt_feats=None, src_last=None,
                tgt_last=None) -> dict:
        """Registers src to tgt. src_last, tgt_last, optional: last_stage() of each, for attention_match 'stage'
        when src_feats, tgt_feats are given (else the backbone runs again for them). Returns a dict (M source
        superpoints, N target superpoints):
        src_xyz (M, 3), tgt_xyz (N, 3); src_corr (M, 3): predicted correspondences in the target frame;
        tgt_corr (N, 3): in the source frame; src_overlap, tgt_overlap: logits (M,), (N,); src_feats (M, D),
        tgt_feats (N, D): conditioned features; src_match (M, D or 2D), tgt_match: what the attention hypothesis
        matches (PTTConfig.attention_match); transform (4, 4): T_target_source by weighted Procrustes; in
        training with lambda_local > 0, src_local / tgt_local: [backbone stage s's features (N_s, C_s) for s in
        local_stages]."""
        local = {}
        stages = tuple(self.cfg.local_stages) if self.training and self.cfg.lambda_local > 0 else ()
        src_feats, src_last = self._inputs(src, src_feats, src_last, stages, local, 'src_local')
        tgt_feats, tgt_last = self._inputs(tgt, tgt_feats, tgt_last, stages, local, 'tgt_local')
        fx, fy = self.encoder(src_feats, tgt_feats, src.tree, tgt.tree)
        corr_x, logit_x, corr_y, logit_y = self.decoder(fx, fy, src.xyz, tgt.xyz)
        out = dict(src_xyz=src.xyz, tgt_xyz=tgt.xyz, src_corr=corr_x, tgt_corr=corr_y,
                   src_overlap=logit_x, tgt_overlap=logit_y, src_feats=fx, tgt_feats=fy,
                   src_match=self.match_features(src_feats, fx, src_last),
                   tgt_match=self.match_features(tgt_feats, fy, tgt_last), **local)
        out['transform'] = self.estimate_transform(out)
        return out

    def _inputs(self, scan: ScanInput, feats, last, stages: tuple, local: dict, key: str):
        """forward()'s input of one cloud: (embed() (M, D), last_stage() (M, C) for attention_match 'stage', else
        `last`), from one backbone run where `feats` is None; that run's `stages` features go to local[key]
        (None without stages)."""
        on_stage = self.cfg.attention_match == 'stage'
        if feats is None:
            wanted = stages + ((self.cfg.backbone.num_stages - 1,) if on_stage else ())
            feats, _, found = self.embed_stages(scan, wanted)
            if on_stage:
                last = found.pop()[scan.tree.order]
            local[key] = found if stages else None
        elif on_stage and last is None:
            last = self.last_stage(scan)
        return feats, last

    def match_features(self, feats: torch.Tensor, conditioned: torch.Tensor, last=None) -> torch.Tensor:
        """What the attention hypothesis matches of one cloud: the encoder's input (M, D) and output (M, D) ->
        (M, D) the output, (M, 2D) both, each unit length ('residual'), or with last (M, C), the last stage's
        features (last_stage()), those plus the output lifted to C ('stage'; PTTConfig.attention_match)."""
        if self.cfg.attention_match == 'output':
            return conditioned
        if self.cfg.attention_match == 'stage':
            return last + self.match_lift(conditioned)
        return torch.cat([nn.functional.normalize(feats, dim=-1), nn.functional.normalize(conditioned, dim=-1)], 1)

    @staticmethod
    def correspondences(out: dict):
        """Both directions' correspondences as one set: src (M+N, 3) in the source frame, dst (M+N, 3) in the
        target frame, weights (M+N,) the overlap probabilities: (x~, y^) with o^x and (x^, y~) with o^y."""
        src = torch.cat([out['src_xyz'], out['tgt_corr']])
        dst = torch.cat([out['src_corr'], out['tgt_xyz']])
        return src, dst, torch.cat([out['src_overlap'], out['tgt_overlap']]).sigmoid()

    @staticmethod
    def estimate_transform(out: dict) -> torch.Tensor:
        """Weighted Procrustes on both directions' correspondences."""
        return weighted_procrustes(*PointTreeTransformer.correspondences(out))

    # ---- fine matching (model/fine.py) -----------------------------------------------------------------
    def fine_steps(self, src: FirstStage, tgt: FirstStage, src_first: torch.Tensor = None,
                   tgt_first: torch.Tensor = None, iterations: int = None):
        """FineMatcher.forward() on a nearly aligned pair (the source already moved near the target's frame and
        gridded there). src_first / tgt_first: their first-stage backbone features (embed_with_first()), computed
        here when None. Returns (its steps, the source points that matched (N, 3): FineMatcher.subset()). Needs
        cfg.fine."""
        if self.fine is None:
            raise ValueError('this model has no fine matcher (PTTConfig.fine is False)')
        if src_first is None:
            src_first = self.backbone.first_stage(src.conv_nbr, src.conv_w)
        if tgt_first is None:
            tgt_first = self.backbone.first_stage(tgt.conv_nbr, tgt.conv_w)
        xs, ds = src.points, self.fine.describe(src_first, src.conv_nbr, src.conv_w)
        dt = self.fine.describe(tgt_first, tgt.conv_nbr, tgt.conv_w)
        keep = self.fine.subset(len(xs), xs.device)
        if keep is not None:
            xs, ds = xs[keep], ds[keep]
        return self.fine(xs, ds, tgt.points, dt, self.cfg.fine_iterations if iterations is None else iterations), xs

    def fine_transform(self, src: FirstStage, tgt: FirstStage, src_first=None, tgt_first=None,
                       iterations: int = None) -> torch.Tensor:
        """The fine matcher's correction (4, 4) of a nearly aligned pair, identity when nothing matched."""
        steps, _ = self.fine_steps(src, tgt, src_first, tgt_first, iterations)
        return steps[-1][0] if steps else torch.eye(4, dtype=src.points.dtype, device=src.points.device)

    def fine_loss(self, src: ScanInput, tgt: ScanInput, T: torch.Tensor, iterations: int = None) -> dict:
        """Trains the fine matcher alone: the backbone runs without gradients. T (4, 4) maps src onto tgt (a
        nearly aligned pair: DataConfig.prealign_prob)."""
        a, b = src.first_stage, tgt.first_stage
        with torch.no_grad():
            src_first = self.backbone.first_stage(a.conv_nbr, a.conv_w)
            tgt_first = self.backbone.first_stage(b.conv_nbr, b.conv_w)
        steps, xs = self.fine_steps(a, b, src_first, tgt_first, iterations)
        fv = self.cfg.backbone.first_voxel
        return FineMatcher.loss(steps, xs, b.points, T, overlap_radius=fv, correct_radius=fv / 2)

    # ---- training --------------------------------------------------------------------------------------
    def overlap_labels(self, src: ScanInput, tgt: ScanInput, T: torch.Tensor):
        """Soft superpoint labels: the share of a superpoint's first-stage points within r_o of the other cloud."""
        def labels(a: ScanInput, b: ScanInput, T_ab):
            moved = apply_transform(T_ab, a.first_points).cpu().numpy()
            dist, _ = KDTree(b.first_points.cpu().numpy()).query(moved, k=1)
            hit = torch.from_numpy((dist < self.cfg.r_o).astype(np.float32)).to(a.xyz.device)
            n = len(a.xyz)
            total = hit.new_zeros(n).index_add_(0, a.dense_of_first, hit)
            count = torch.bincount(a.dense_of_first, minlength=n).clamp(min=1)
            return total / count
        with torch.no_grad():
            return labels(src, tgt, T), labels(tgt, src, torch.linalg.inv(T))

    def loss(self, out: dict, src: ScanInput, tgt: ScanInput, T: torch.Tensor) -> dict:
        """T (4, 4) ground truth T_target_source. Returns the losses and their weighted sum 'loss' (and 'match', the
        matching decoder's InfoNCE, when lambda_match > 0)."""
        c = self.cfg
        T = T.to(out['src_xyz'])
        lab_x, lab_y = self.overlap_labels(src, tgt, T)
        T_inv = torch.linalg.inv(T)
        l_o = losses.overlap_loss(out['src_overlap'], lab_x) + losses.overlap_loss(out['tgt_overlap'], lab_y)
        l_c = (losses.correspondence_loss(out['src_corr'], out['src_xyz'], T, lab_x)
               + losses.correspondence_loss(out['tgt_corr'], out['tgt_xyz'], T_inv, lab_y))
        fx = nn.functional.normalize(out['src_feats'], dim=-1)
        fy = nn.functional.normalize(out['tgt_feats'], dim=-1)
        l_f = (losses.info_nce_loss(fx, fy, out['src_xyz'], out['tgt_xyz'], T, self.feat_proj, c.m, 2 * c.m)
               + losses.info_nce_loss(fy, fx, out['tgt_xyz'], out['src_xyz'], T_inv, self.feat_proj.t(), c.m,
                                      2 * c.m))
        total = l_o + c.lambda_corr * l_c + c.lambda_feat * l_f
        parts = dict(overlap=l_o.detach(), corr=l_c.detach(), feat=l_f.detach(),
                     overlap_ratio=(lab_x.mean() + lab_y.mean()).detach() / 2)
        if c.lambda_match > 0 and c.decoder == 'matching':
            # the decoder's softmax itself: each superpoint's nearest true partner within m/2 against all others
            match = self.decoder.match_logits
            l_m = (losses.logits_nce_loss(match(out['src_feats'], out['tgt_feats']), out['src_xyz'], out['tgt_xyz'],
                                          T, c.m / 2, c.m / 2)
                   + losses.logits_nce_loss(match(out['tgt_feats'], out['src_feats']), out['tgt_xyz'],
                                            out['src_xyz'], T_inv, c.m / 2, c.m / 2))
            total = total + c.lambda_match * l_m
            parts['match'] = l_m.detach()
        if c.lambda_attention > 0:
            l_a = losses.local_match_loss(out['src_match'], out['tgt_match'], out['src_xyz'], out['tgt_xyz'], T, c.m,
                                          c.local_temperature, lab_x, lab_y)
            total = total + c.lambda_attention * l_a
            parts['attention'] = l_a.detach()
        if c.lambda_local > 0 and out.get('src_local') is not None and out.get('tgt_local') is not None:
            l_l = sum(losses.local_match_loss(fx_s, fy_s, src.pyramid.points[s], tgt.pyramid.points[s], T,
                                              c.backbone.first_voxel * 2 ** s, c.local_temperature)
                      for s, fx_s, fy_s in zip(c.local_stages, out['src_local'], out['tgt_local']))
            total = total + c.lambda_local * l_l
            parts['local'] = l_l.detach()
        return dict(loss=total, **parts)

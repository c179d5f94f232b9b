"""Network configuration: the paper's values as defaults, plus a smaller profile that trains on 2 CPU cores."""
from dataclasses import asdict, dataclass, field, fields


@dataclass
class BackboneConfig:
    """KPConv backbone: stage s works on a grid of `first_voxel * 2**s` metres."""
    first_voxel: float = 0.3
    num_stages: int = 5
    widths: tuple = (64, 128, 256, 512, 1024)
    kernel_points: int = 15
    conv_radius: float = 2.5      # neighbourhood radius, in voxels of the stage
    kernel_extent: float = 1.2    # influence radius of one kernel point, in voxels
    max_neighbors: int = 26
    blocks_per_stage: int = 1     # plain residual blocks after each (strided) block

    @property
    def last_voxel(self) -> float:
        return self.first_voxel * 2 ** (self.num_stages - 1)


@dataclass
class PTTConfig:
    """The whole network. `m` (the last backbone voxel) sets the tree voxel V and the loss radii."""
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    d_model: int = 256
    num_heads: int = 8
    num_layers: int = 6           # encoder layers L_e
    tree_layers: int = 3          # L_tau
    top_s: int = 8                # S
    tree_voxel_scale: float = 2.0  # V = tree_voxel_scale * m; the paper says V = m, but superpoints already lie
    #                                on the m grid, so V = m would make the middle layer a copy of the densest
    group_factor: int = 2         # each coarser tree layer uses a grid `group_factor` times larger (N <= 8)
    attention: str = 'pta'        # 'pta' (Point Tree Attention) or 'standard' (the paper's PTT_ST ablation)
    positional: str = 'sinusoidal'   # the encoder's positions: 'sinusoidal' (the paper), 'geometric' or 'none';
    #                                  see model/positions.py
    ffn_factor: int = 2
    decoder: str = 'coords'       # 'coords' (the paper's MLP), 'offsets' or 'matching'; see model/decoder.py
    coord_scale: float = 10.0     # the MLP decoders predict coordinates in units of this many metres
    max_points: int = 30000       # cap on input points after the first voxel grid
    # fine matching below the superpoints (not the paper; model/fine.py), on the first backbone stage
    fine: bool = False
    fine_dim: int = 64
    fine_neighbors: int = 16
    fine_radius: float = 0.0      # search radius around each source point; 0 means 3 * first_voxel
    fine_iterations: int = 3
    fine_max_points: int = 1500   # source points that match, at most (an evenly strided subset; 0: all). Measured
    #                               on a KITTI pair (5.8k first-stage points), 6 iterations: all 110 ms, 1500 40 ms,
    #                               the same accuracy on the registration_targets sets
    # loss
    overlap_radius: float = 0.0   # r_o; 0 means 2 * first_voxel
    lambda_corr: float = 1.0
    lambda_feat: float = 0.1
    lambda_match: float = 0.0     # not the paper: InfoNCE on the matching decoder's logits (decoder 'matching')
    lambda_local: float = 0.0     # not the paper: InfoNCE on the features of backbone stages `local_stages` (what
    #                               the Registrar's local hypothesis matches), summed over the stages
    lambda_attention: float = 0.0   # not the paper: the same InfoNCE on the encoder's conditioned superpoint
    #                                 features (what the attention hypothesis matches), weighted by overlap
    attention_match: str = 'output'   # what the attention hypothesis matches: the encoder's 'output', or
    #                                   'residual': its input and output side by side (each unit length), so
    #                                   that training adds to what the backbone hands it instead of replacing it;
    #                                   'stage': the last backbone stage's features plus the output lifted to
    #                                   their width by a zero-initialised map (untrained: the stage's own matches)
    local_stages: tuple = (2,)
    local_temperature: float = 0.1   # cosine similarity / this = the InfoNCE logits

    @property
    def m(self) -> float:
        return self.backbone.last_voxel

    @property
    def fine_search_radius(self) -> float:
        return self.fine_radius or 3.0 * self.backbone.first_voxel

    @property
    def r_o(self) -> float:
        return self.overlap_radius or 2.0 * self.backbone.first_voxel

    @classmethod
    def paper_kitti(cls) -> 'PTTConfig':
        return cls()

    @classmethod
    def cpu(cls) -> 'PTTConfig':
        """Small profile: trains in hours on 2 CPU cores and runs a KITTI pair in a few hundred ms."""
        return cls(backbone=BackboneConfig(first_voxel=0.6, num_stages=4, widths=(32, 64, 96, 128),
                                           max_neighbors=20, blocks_per_stage=1),
                   d_model=96, num_heads=4, num_layers=3, max_points=12000)

    def to_dict(self) -> dict:
        d = asdict(self)
        d['backbone']['widths'] = list(d['backbone']['widths'])
        d['local_stages'] = list(d['local_stages'])
        return d

    @classmethod
    def from_dict(cls, d: dict) -> 'PTTConfig':
        d = dict(d)
        backbone = dict(d.pop('backbone', {}))
        if 'widths' in backbone:
            backbone['widths'] = tuple(backbone['widths'])
        if 'local_stage' in d:   # the field of the first local-feature runs: one stage
            d['local_stages'] = (d.pop('local_stage'),)
        if 'local_stages' in d:
            d['local_stages'] = tuple(d['local_stages'])
        if 'residual_coords' in d:   # the field of the first shipped weights
            if d.pop('residual_coords'):
                d['decoder'] = 'offsets'
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f'unknown model config keys: {sorted(unknown)}')
        return cls(backbone=BackboneConfig(**backbone), **d)


PROFILES = {'paper_kitti': PTTConfig.paper_kitti, 'cpu': PTTConfig.cpu}

"""RegistrarConfig: every setting of the registration runtime, the only place where its defaults are written.

Sections: preprocess, network, search, local, refine, scoring, landmarks, gates. Each field carries its help text (and,
for the node, its allowed values or minimum) in its metadata: `register_node`'s parameters (`refine.method`, ...),
`config/register_node.yaml`, `register_node --help` and `ptt eval --config` are all generated from these fields.
"""
from dataclasses import MISSING, asdict, dataclass, field, fields, replace

from ptt_ros.errors import UserError


def setting(default, help, choices=None, minimum=None, exclusive=False):
    """A config field: default, one-line help, allowed values or (inclusive unless `exclusive`) minimum."""
    return field(default=default, metadata=dict(help=help, choices=choices, minimum=minimum, exclusive=exclusive))


# the hypotheses a registration can name; local and bev by default: beside them the attention changed no pair of
# the real validation or training parts (far, near, any yaw from one start, negatives) and cost 1-2 s a far pair
# (bench/setting_sweep.py, bench/local_yaw.py), the overlap none at 1 s a far pair; the decoder's pose changed no pair
HYPOTHESES = ('local', 'attention', 'overlap', 'decoder', 'bev')   # attention: the encoder's conditioned features,
#                     matched and solved as the local ones; overlap: the local solves on the superpoints the decoder
#                     predicts in the overlap; bev: registrar/bev.py
DEFAULT_HYPOTHESES = ('local', 'bev')
# headings of a global registration of two scans (any relative yaw): with the local hypothesis 4 registered all 30
# such pairs of the real validation parts, 2 of them 28 (bench/registration_targets.py --sets real --ablate)
GLOBAL_HEADINGS = 4


@dataclass(frozen=True)
class PreprocessConfig:
    voxel_size: float = setting(0.3, 'voxel grid (m) applied before the network; 0 disables it', minimum=0.0)
    min_range: float = setting(0.0, 'points nearer than this (m) to the sensor are dropped', minimum=0.0)
    max_range: float = setting(100.0, 'points farther than this (m) from the sensor are dropped', minimum=0.0,
                               exclusive=True)
    max_points: int = setting(60000, 'cap on points per scan after the voxel grid (random subset, fixed seed)',
                              minimum=100)
    scale: float = setting(0.0, 'every length setting (grids, radii, noise bounds, GICP distances) times this; 0: '
                                'chosen from each scan\'s extent, 1 on street scans (registrar/scale.py)',
                           minimum=0.0)


@dataclass(frozen=True)
class NetworkConfig:
    weights: str = setting('', "checkpoint file with its .json card; '' uses the shipped weights/ptt_attention.pt")
    device: str = setting('auto', "inference device: 'cpu', 'cuda' (or 'cuda:N'), or 'auto' (cuda when available)",
                          choices=('cpu', 'cuda', 'auto'))
    threads: int = setting(2, 'threads of the backbone pyramid (neighbour search, kernel weights)', minimum=1)
    # 0.8 (0.48 m): real pairs 20-24 m apart of the validation parts, global mode: 24 of 32 right against 21 at
    # 1.0 (0.7: 23); the near and global sets the same (bench/confidence.py, model card)
    grid_scale: float = setting(0.8, "the backbone's voxel grids at this multiple of the weights' own (their first "
                                     "voxel, 0.6 m in the shipped weights); the scoring and overlap radii follow",
                                minimum=0.0, exclusive=True)


@dataclass(frozen=True)
class SearchConfig:
    hypotheses: tuple = setting(DEFAULT_HYPOTHESES, "the network's pose hypotheses that compete (with the caller's "
                                                    "prior, when given): 'local' (backbone matches + robust "
                                                    "solver), 'attention' (the encoder's conditioned features, "
                                                    "matched and solved alike), 'overlap' (the local solves of "
                                                    "the last stage's superpoints the decoder's overlap scores "
                                                    "rank highest), 'decoder' (the paper's weighted "
                                                    "Procrustes), 'bev' (the scans' structure from above, "
                                                    "correlated at every yaw); the decoder's pose stands in when "
                                                    "none gives one")
    attention_below: float = setting(0.6, "with 'attention' or 'overlap' among the hypotheses: the encoder runs and "
                                          'their poses compete only where the best local solve or prior aligns less '
                                          'structure than this (1: in every estimate)', minimum=0.0)
    bev_below: float = setting(0.6, "with 'bev' among the hypotheses: its poses compete only where the best "
                                    'hypothesis needing no encoder aligns less structure than this (1: in every '
                                    'estimate); never below scale 1 (a room)', minimum=0.0)
    bev_cell: float = setting(1.0, "the 'bev' occupancy grid's cell (m)", minimum=0.0, exclusive=True)
    bev_peaks: int = setting(2, "the 'bev' correlation peaks tightened and scored, best first", minimum=1)
    headings: int = setting(0, 'global registration: the network also runs on the source turned in 360/headings '
                               'degree steps, and the pose that aligns the most structure wins (0 or 1: one start)',
                            minimum=0)
    retry_confidence: float = setting(0.9, 'without a prior, a one-start result the gates reject or less confident '
                                           'than this is searched again at retry_headings headings', minimum=0.0)
    retry_headings: int = setting(GLOBAL_HEADINGS, 'headings of that retry, the other starts of a global search '
                                                   '(0 or 1: no retry)', minimum=0)
    room_headings: int = setting(8, 'below scale 1 (a room) a pair without a prior is searched at this many '
                                    'headings at once, the other headings\' poses its rivals (0 or 1: as a street)',
                                 minimum=0)
    retry_starts: int = setting(6, 'how many of the best heading starts (ranked by their local solves, or with '
                                   "'decoder' among the hypotheses by the full estimate) are estimated in full",
                                minimum=1)
    retry_below: float = setting(0.6, 'the next best heading start gets its full estimate while the best aligns '
                                      'under this', minimum=0.0)
    enough_inliers: int = setting(20, 'without the decoder among the hypotheses, a multi-start search stops at the '
                                      'first start whose local solve has this many inliers and aligns retry_below '
                                      '(weak solves, 3-10 inliers, can align as much a few degrees off)', minimum=1)
    prior_first: bool = setting(True, "with a prior and GICP (odometry): GICP from the prior first, kept without "
                                      "the network when the weights' 'prior' calibration is confident enough")
    fine_iterations: int = setting(-1, "iterations of the weights' fine matcher after the estimate; -1: the weights' "
                                       "own count without GICP, 0 with it", minimum=-1)


@dataclass(frozen=True)
class LocalConfig:
    """The local hypothesis: mutual matches of backbone stage features, pruned by max clique and solved by GNC
    (KISS-Matcher), one hypothesis a stage."""
    stages: tuple = setting((2, 3), 'backbone stages whose features are matched, each a hypothesis (grid: first '
                                    'voxel * 2^stage; those the weights lack are left out); on the real validation '
                                    'parts 2 and 3 together registered pairs that each alone missed')
    noise_bound: float = setting(1.2, 'max-clique and solver noise bound (m): matches agree within it',
                                 minimum=0.0, exclusive=True)
    # 8: the validation parts' far pairs 25 of 32 right and none accepted wrong, against 24 and 1 at 0 (4: 22 and
    # 2; 6: 23 and 2; 10: 26 and 0); their near and global pairs 75 of 75 at each (bench/setting_sweep.py)
    min_range: float = setting(8.0, 'stage points nearer than this (m, horizontally) to the sensor are not matched '
                                    '(unless that leaves under half a scan\'s): the vehicle\'s own returns and '
                                    'the first ground rings lie alike in every scan and pull the solve to the '
                                    'identity', minimum=0.0)
    # 'gnc': with the patches the validation parts' far pairs 32 of 32 right and accepted, near and global 75 of 75,
    # 20 negatives and the indoor validation drives as with 'both' (bench/setting_sweep.py, bench/indoor_sets.py);
    # KISS-Matcher's Quatro answers the same matches differently after other solves in the process
    solver: str = setting('gnc', "the robust solver after max-clique pruning: 'gnc' (GNC-TLS, any rotation), "
                                 "'quatro' (yaw and translation only: both scans level, as on a ground vehicle) "
                                 "or 'both' (each a hypothesis)", choices=('gnc', 'quatro', 'both'))
    min_matches: int = setting(10, 'fewer mutual matches drop the hypothesis', minimum=3)
    min_inliers: int = setting(3, 'fewer solver inliers drop the hypothesis', minimum=3)
    patch_pairs: int = setting(128, "coarse to fine: the last of `stages`' superpoint pairs matched best (dual "
                                    "softmax), whose patches' points of the first of `stages` are matched mutually "
                                    "within each pair and solved, one more hypothesis; 0: off", minimum=0)
    patch_radius: float = setting(3.84, "a patch: the finer stage's points within this (m) of a superpoint",
                                  minimum=0.0, exclusive=True)
    overlap_share: float = setting(0.5, "the 'overlap' hypothesis: the share of each scan's last-stage superpoints, "
                                        "those the decoder's overlap scores rank highest, that it matches",
                                   minimum=0.0, exclusive=True)
    patches_only: bool = setting(False, "with patch_pairs, the first of `stages` is matched inside the patches only, "
                                        "not over the whole scans as well")


@dataclass(frozen=True)
class RefineConfig:
    method: str = setting('gicp', "refinement after the network: 'gicp' (small_gicp) or 'none'",
                          choices=('gicp', 'none'))
    resolution: float = setting(0.5, "GICP's voxel grid (m), at least preprocess.voxel_size (coarser is faster)",
                                minimum=0.0, exclusive=True)
    prior_resolution: float = setting(0.75, "GICP's grid (m) of the source aligned from the caller's prior (the "
                                            "odometry's guess), at least preprocess.voxel_size; 0: "
                                            "refine.resolution. The target keeps refine.resolution's grid",
                                      minimum=0.0)
    threads: int = setting(2, 'threads of GICP', minimum=1)
    distances: tuple = setting((3.0, 0.75), 'GICP rounds: max correspondence distance (m) of each, wide first')
    prior_distances: tuple = setting((0.75,), "the same from the caller's prior (odometry's constant-velocity "
                                              "guess, at 10 Hz well within the fine round)")
    max_iterations: int = setting(30, 'GICP iterations per round', minimum=1)
    reuse_m: float = setting(1.0, 'a pose this close (m) to a GICP result computed beforehand reuses it (GICP '
                                  'gathers correspondences within the first round distance)', minimum=0.0)
    reuse_deg: float = setting(2.0, 'the same in degrees', minimum=0.0)


@dataclass(frozen=True)
class ScoringConfig:
    align_radius: float = setting(0.0, 'a source structure point aligns within this (m) of the target; 0: twice '
                                       'the first backbone voxel', minimum=0.0)
    inlier_radius: float = setting(0.0, 'decoder correspondences within this (m) of the pose are inliers; 0: the '
                                        'superpoint voxel', minimum=0.0)
    fine_tolerance: float = setting(0.03, "the fine matcher's correction is kept unless it aligns this much less "
                                          "(a sharper pose moves points across the radius either way)", minimum=0.0)
    # 2.5: the real training parts' far pairs' one wrong pose accepted (37 m along a straight road, a 2 m shift
    # aligned as much) flagged; every other pair of both parts, their negatives and the indoor validation drives
    # unchanged (bench/setting_sweep.py, bench/indoor_sets.py)
    weak_probe: float = setting(2.5, "the pose shifted this far (m) both ways along the target's weakest horizontal "
                                     "direction counts among its rivals (the margin evidence): a pose that aligns "
                                     "as well a few metres along a road is not pinned along it; 0: off",
                                minimum=0.0)


@dataclass(frozen=True)
class LandmarkConfig:
    min_points: int = setting(6, "a degenerate target's shift is settled when this many landmark points agree",
                              minimum=1)
    ratio: float = setting(2.5, 'and this many times as many as on any shift `apart` m away', minimum=1.0)
    span: float = setting(30.0, 'shifts (m) searched along the weak direction, either way', minimum=0.0,
                          exclusive=True)
    step: float = setting(0.25, 'shift step (m)', minimum=0.0, exclusive=True)
    apart: float = setting(1.5, 'a rival shift lies this far (m) from the best; less travel tells nothing',
                           minimum=0.0)
    tolerance: float = setting(0.5, 'a source landmark agrees within this (m) of a target landmark', minimum=0.0,
                               exclusive=True)
    reaches: tuple = setting((40.0, 60.0), 'landmarks within each reach (m) are tried in turn, nearest first')


@dataclass(frozen=True)
class GatesConfig:
    min_confidence: float = setting(0.0, "confidence a pose needs to succeed; 0: the threshold chosen with the "
                                         "weights' calibration (without one: 0.25 of structure alignment)",
                                    minimum=0.0)
    min_inlier_ratio: float = setting(0.0, 'share of overlap-weighted decoder correspondences that must agree '
                                           '(0: not gated; above 0 the encoder and decoder run on every pair)',
                                      minimum=0.0)
    min_gicp_inlier_ratio: float = setting(0.3, 'share of source points GICP must pair', minimum=0.0)
    min_observability: float = setting(0.03, "target's horizontal observability below this: degenerate (a "
                                             "corridor)", minimum=0.0)
    # 3: the smallest validation scans that register right at scale 1 (velodyne32_pair, median range 8.8 m;
    # balm_realworld, 6.7-9.6 m) stay in with room to spare under the calibration file's domain (its street scans)
    domain_margin: float = setting(3.0, "a scan whose median horizontal range after preprocessing (in its scale's "
                                        "units) or share of the horizon is under the smallest of the "
                                        "calibration's scans divided by this is rejected (out_of_domain); 0: never",
                                   minimum=0.0)
    # 0.075: on the real validation parts with the sources cut to 20 / 30 m of range the calibration accepted 11 / 6
    # wrong poses (at up to 0.99), each with a margin of 0.063 or less, and every right pose, whole or cut, had 0.089
    # or more (bench/setting_sweep.py --reach)
    min_margin: float = setting(0.075, "a pose that aligns less than this more structure than its best rival (a "
                                       "hypothesis or weak probe at least 2 m / 5 deg away: the 'margin' evidence) "
                                       "is ambiguous and rejected (at scale 1, street scans, and not in a corridor, "
                                       "which the degenerate gate handles); 0: off", minimum=0.0)
    partial_view: float = setting(0.9, "a pair where a scan sees less of the horizon than this (domain.scan_coverage:"
                                       " 0.98-1.0 on most street scans, 0.76-0.99 on the 128-beam drive's) is a "
                                       "partial view", minimum=0.0)
    # 0.85: on the real validation parts' pairs with the source cut to 270 / 180 / 120 deg of view the calibration
    # accepted wrong poses at 0.76-0.83 (1-2 of 87 a cut) and at 0.85 none, 2-5 right poses fewer; whole views as
    # before (bench/setting_sweep.py --crop)
    partial_confidence: float = setting(0.85, "the least confidence a partial view's pose is accepted "
                                        "at (above the calibration's threshold: a wrong pose of a partial view "
                                        "keeps more of its evidence than a whole view's); 0: the calibration's "
                                        "threshold", minimum=0.0)


SECTIONS = dict(preprocess=PreprocessConfig, network=NetworkConfig, search=SearchConfig, local=LocalConfig,
                refine=RefineConfig, scoring=ScoringConfig, landmarks=LandmarkConfig, gates=GatesConfig)

# Registrar.from_pretrained's keyword names -> (section, field)
FLAT_NAMES = dict(
    weights=('network', 'weights'), device=('network', 'device'), refine=('refine', 'method'),
    voxel_size=('preprocess', 'voxel_size'), min_range=('preprocess', 'min_range'),
    max_range=('preprocess', 'max_range'), max_points=('preprocess', 'max_points'),
    gicp_resolution=('refine', 'resolution'), headings=('search', 'headings'),
    fine_iterations=('search', 'fine_iterations'), retry_below=('search', 'retry_below'),
    min_confidence=('gates', 'min_confidence'), min_inlier_ratio=('gates', 'min_inlier_ratio'),
    min_gicp_inlier_ratio=('gates', 'min_gicp_inlier_ratio'), min_observability=('gates', 'min_observability'),
    inlier_radius=('scoring', 'inlier_radius'), align_radius=('scoring', 'align_radius'),
    landmark_min=('landmarks', 'min_points'), landmark_ratio=('landmarks', 'ratio'))


@dataclass(frozen=True)
class RegistrarConfig:
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    local: LocalConfig = field(default_factory=LocalConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    scoring: ScoringConfig = field(default_factory=ScoringConfig)
    landmarks: LandmarkConfig = field(default_factory=LandmarkConfig)
    gates: GatesConfig = field(default_factory=GatesConfig)

    def __post_init__(self):
        validate(self)

    def to_dict(self) -> dict:
        """{section: {field: value}} with lists for tuples (YAML-ready)."""
        def plain(value):
            return [plain(v) for v in value] if isinstance(value, (tuple, list)) else value
        return {name: {k: plain(v) for k, v in asdict(getattr(self, name)).items()} for name in SECTIONS}

    @classmethod
    def from_dict(cls, values: dict) -> 'RegistrarConfig':
        """The inverse of to_dict(); missing sections or fields take their defaults, unknown ones are a UserError."""
        values = values or {}
        unknown = sorted(set(values) - set(SECTIONS))
        if unknown:
            raise UserError(f'unknown registrar config section {unknown[0]!r} (expected {", ".join(SECTIONS)})')
        return cls(**{name: _section(name, values.get(name) or {}) for name in SECTIONS})

    def with_values(self, values: dict) -> 'RegistrarConfig':
        """A copy with {'section.field': value} (or from_pretrained's flat names, FLAT_NAMES) replaced."""
        changes = {}
        for key, value in values.items():
            section, name = FLAT_NAMES.get(key) or (key.split('.', 1) + [''])[:2]
            if section not in SECTIONS or name not in {f.name for f in fields(SECTIONS[section])}:
                raise UserError(f'unknown registrar setting {key!r}')
            changes.setdefault(section, {})[name] = _converted(section, name, value)
        return replace(self, **{s: replace(getattr(self, s), **c) for s, c in changes.items()})

    def to_yaml(self, path):
        import yaml
        with open(path, 'w') as handle:
            yaml.safe_dump(self.to_dict(), handle, sort_keys=False)

    @classmethod
    def from_yaml(cls, path) -> 'RegistrarConfig':
        import yaml
        try:
            with open(path) as handle:
                values = yaml.safe_load(handle)
        except OSError as error:
            raise UserError(f'cannot read registrar config {path}: {error.strerror}') from None
        except yaml.YAMLError as error:
            raise UserError(f'registrar config {path} is not valid YAML: {str(error).splitlines()[0]}') from None
        if values is not None and not isinstance(values, dict):
            raise UserError(f'registrar config {path}: expected a mapping of sections')
        return cls.from_dict(values)


def _converted(section, name, value):
    """`value` for setting `section`.`name`: lists, a comma-separated string ('local,bev') or a single value become
    tuples (of numbers where the default's are), ints become floats where the default is a float."""
    default = next(f for f in fields(SECTIONS[section]) if f.name == name).default
    if isinstance(default, tuple):
        items = [v.strip() for v in value.split(',') if v.strip()] if isinstance(value, str) else \
            list(value) if isinstance(value, (list, tuple)) else [value]
        kind = type(default[0]) if default and type(default[0]) in (int, float) else None
        if kind is not None:
            try:
                numbers = [float(v) for v in items]
            except (TypeError, ValueError):
                numbers = None
            if numbers is None or kind is int and not all(v.is_integer() for v in numbers):
                raise UserError(f'{section}.{name}: expected a list of {"integers" if kind is int else "numbers"}, '
                                f'got {value!r}')
            items = [kind(v) for v in numbers]
        return tuple(items)
    if isinstance(default, float) and type(value) is int:
        return float(value)
    return value


def _section(name, values: dict):
    cls = SECTIONS[name]
    if not isinstance(values, dict):
        raise UserError(f'registrar config section {name!r}: expected a mapping')
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise UserError(f'unknown registrar setting {name}.{unknown[0]}')
    return cls(**{k: _converted(name, k, v) for k, v in values.items()})


def check_value(name, value, default, meta):
    """`value` for setting `name` checked against its default's type and its metadata; UserError in one line."""
    kind = type(default)
    if kind is float and type(value) is int:
        value = float(value)
    if kind is tuple and isinstance(value, list):
        value = tuple(value)
    if type(value) is not kind:
        raise UserError(f'{name}: expected {_type_name(default)}, got {value!r}')
    if kind is float and value != value or kind is float and value in (float('inf'), float('-inf')):
        raise UserError(f'{name}: {value!r} is not a finite number')
    choices = meta.get('choices')
    cuda_index = name.endswith('device') and isinstance(value, str) and value.startswith('cuda:') and \
        value[5:].isdigit()
    if choices is not None and value not in choices and not cuda_index:
        raise UserError(f'{name}: {value!r} is not one of {", ".join(choices)}')
    minimum = meta.get('minimum')
    if minimum is not None and (value <= minimum if meta.get('exclusive') else value < minimum):
        raise UserError(f"{name}: {value!r} must be {'>' if meta.get('exclusive') else '>='} {minimum:g}")
    return value


def _type_name(value):
    return {bool: 'a bool', int: 'an integer', float: 'a double', str: 'a string', tuple: 'a list'}.get(
        type(value), type(value).__name__)


def validate(config: RegistrarConfig):
    """UserError in one line for a value out of range or settings that cannot combine."""
    for name in SECTIONS:
        section = getattr(config, name)
        for f in fields(section):
            default = f.default if f.default is not MISSING else f.default_factory()
            check_value(f'{name}.{f.name}', getattr(section, f.name), default, f.metadata)
    pre = config.preprocess
    if pre.min_range >= pre.max_range:
        raise UserError(f'preprocess.min_range {pre.min_range:g} must be below preprocess.max_range '
                        f'{pre.max_range:g}')
    for name in ('distances', 'prior_distances'):
        if not getattr(config.refine, name) or min(getattr(config.refine, name)) <= 0:
            raise UserError(f'refine.{name}: need at least one positive distance')
    unknown = sorted(set(config.search.hypotheses) - set(HYPOTHESES))
    if unknown or not config.search.hypotheses:
        raise UserError(f'search.hypotheses: {unknown[0]!r} is not one of {", ".join(HYPOTHESES)}' if unknown else
                        f'search.hypotheses: name at least one of {", ".join(HYPOTHESES)}')


def expand_options(options: dict) -> dict:
    """from_pretrained's options as config settings: `threads` sets the pyramid's and GICP's, None leaves the
    default (fine_iterations None: -1)."""
    options = dict(options)
    if 'threads' in options:
        threads = options.pop('threads')
        options.update({'network.threads': threads, 'refine.threads': threads})
    if options.get('fine_iterations', 0) is None:
        options['fine_iterations'] = -1
    return {k: v for k, v in options.items() if v is not None}

"""The parameters of `register_node`: names, defaults, descriptions and validation (pure Python, no rclpy).

`PARAMETERS` is the single list the node declares, `--help` prints and `config/register_node.yaml` mirrors.
`validate(values)` turns a {name: value} dict into a `NodeConfig` or raises UserError in one line.
"""
import math
from dataclasses import dataclass

from ptt_ros.errors import UserError


@dataclass(frozen=True)
class Spec:
    """One parameter: its name, default (which fixes its type), description and allowed values (or None)."""
    name: str
    default: object
    description: str
    choices: tuple = None
    minimum: float = None      # inclusive unless `exclusive`
    exclusive: bool = False


PARAMETERS = (
    Spec('mode', 'sequence', "'sequence': odometry from input_topic; 'pair': register each source_topic cloud to "
                             "the target_topic cloud with the nearest stamp", choices=('sequence', 'pair')),
    Spec('input_topic', '/points', 'sequence mode: the LiDAR PointCloud2 topic'),
    Spec('source_topic', '/source/points', 'pair mode: PointCloud2 topic of the clouds to align'),
    Spec('target_topic', '/target/points', 'pair mode: PointCloud2 topic of the clouds to align to'),
    Spec('max_time_diff', 0.05, 'pair mode: largest stamp difference (s) between a matched source and target',
         minimum=0.0, exclusive=True),
    Spec('odom_frame', 'odom', 'sequence mode: world frame of the odometry (the first scan, or the scan after '
                               '~/reset)'),
    Spec('base_frame', '', "sequence mode: child frame of the odometry; '' uses the clouds' frame_id (the pose is "
                           "the LiDAR's)"),
    Spec('weights', '', "checkpoint file; '' uses the shipped default in share/ptt_ros/weights"),
    Spec('device', 'auto', "inference device: 'cpu', 'cuda' (or 'cuda:N'), or 'auto' (cuda when available)",
         choices=('cpu', 'cuda', 'auto')),
    Spec('refine', 'gicp', "refinement after the network: 'gicp' (small_gicp) or 'none'", choices=('gicp', 'none')),
    Spec('voxel_size', 0.3, 'voxel grid size (m) applied before the network', minimum=0.0, exclusive=True),
    Spec('gicp_resolution', 0.5, 'voxel grid (m) of the GICP refinement, at least voxel_size (coarser is faster)',
         minimum=0.0, exclusive=True),
    Spec('threads', 1, 'torch threads for the network, per worker stage (on 2 busy cores, 2 threads made the node '
                       'slower: its small operations pay more in thread hand-offs than they gain)', minimum=1),
    Spec('gicp_threads', 2, 'threads of GICP (small_gicp) and of the backbone pyramid (neighbour search, kernel '
                            'weights); measured on 2 cores, 2 instead of 1 thread: GICP 13 -> 7 ms, pyramid 25.5 -> '
                            '15 ms a simulated 117k-point HDL-64E scan',
         minimum=1),
    Spec('headings', 0, 'pair mode: for clouds at any relative heading, also run the network on the source turned '
                        'in 360/headings degree steps and keep the best pose (costs that many passes; 0: one pass)',
         minimum=0),
    Spec('passes', 1, 'network passes per registration, each on the source moved by the previous estimate (kept '
                      'when it aligns more structure)', minimum=1),
    Spec('fine_iterations', -1, "iterations of the weights' fine matcher after the passes (point-level matching below "
                                "the superpoints); -1: the weights' own count with refine 'none', 0 with 'gicp'",
         minimum=-1),
    Spec('restarts', False, 'when the estimate aligns little structure, start the network again from 26 offsets '
                            '(up to 12 m and 20 deg) around the prior and keep the best pose (costs seconds a scan '
                            'on 2 cores, so off for real-time odometry)'),
    Spec('min_range', 0.0, 'points nearer than this (m) to the sensor are dropped', minimum=0.0),
    Spec('max_range', 100.0, 'points farther than this (m) from the sensor are dropped', minimum=0.0,
         exclusive=True),
    Spec('max_points', 60000, 'cap on points per scan after the voxel grid (random subset, fixed seed)',
         minimum=100),
    Spec('min_points', 100, "scans with fewer finite points are skipped (counted as 'too_few_points')", minimum=1),
    Spec('keyframe_distance', 1.0, 'sequence mode: a scan this far (m) from the keyframe becomes the keyframe; '
                                   '0 with keyframe_angle 0 registers scan to scan', minimum=0.0),
    Spec('keyframe_angle', 0.1745, 'sequence mode: a scan rotated this much (rad) from the keyframe becomes the '
                                   'keyframe', minimum=0.0),
    Spec('qos_reliability', 'best_effort', "input QoS: 'best_effort' (sensor data, what drivers publish) or "
                                           "'reliable'", choices=('best_effort', 'reliable')),
    Spec('qos_depth', 10, 'input QoS history depth', minimum=1),
    Spec('queue_size', 1, 'scans waiting for each worker stage; when full the oldest waiting one is dropped and '
                          'counted (1: the newest scan wins)', minimum=1),
    Spec('pipeline', True, 'sequence mode: prepare the next scan (preprocessing, backbone) while the current one is '
                           'registered, so that a scan costs the slower stage, not both'),
    Spec('prepare_process', True, 'with pipeline on the CPU: the preparing stage runs in a child process, so the two '
                                  'stages do not share one interpreter lock (false: a second thread). The node then '
                                  'grids half of each scan itself and runs GICP from the prior while the child runs '
                                  'the backbone'),
    Spec('publish_tf', True, 'sequence mode: broadcast odom_frame -> base_frame on /tf (needs tf2_msgs); turn off '
                             'where another node owns that transform'),
    Spec('diagnostics_period', 1.0, 'seconds between /diagnostics messages', minimum=0.0, exclusive=True),
)
SPECS = {spec.name: spec for spec in PARAMETERS}


@dataclass(frozen=True)
class NodeConfig:
    """Validated parameter values (see PARAMETERS for meanings)."""
    mode: str
    input_topic: str
    source_topic: str
    target_topic: str
    max_time_diff: float
    odom_frame: str
    base_frame: str
    weights: str
    device: str
    refine: str
    voxel_size: float
    gicp_resolution: float
    threads: int
    gicp_threads: int
    headings: int
    passes: int
    fine_iterations: int
    restarts: bool
    min_range: float
    max_range: float
    max_points: int
    min_points: int
    keyframe_distance: float
    keyframe_angle: float
    qos_reliability: str
    qos_depth: int
    queue_size: int
    pipeline: bool
    prepare_process: bool
    publish_tf: bool
    diagnostics_period: float

    def registrar_options(self):
        """Keyword arguments for Registrar.from_pretrained."""
        return dict(weights=self.weights or None, device=self.device, refine=self.refine,
                    voxel_size=self.voxel_size, min_range=self.min_range, max_range=self.max_range,
                    max_points=self.max_points, gicp_resolution=self.gicp_resolution, threads=self.gicp_threads,
                    headings=self.headings if self.mode == 'pair' else 0, passes=self.passes,
                    fine_iterations=None if self.fine_iterations < 0 else self.fine_iterations,
                    restarts=self.restarts)


def _type_name(value):
    return {bool: 'a bool', int: 'an integer', float: 'a double', str: 'a string'}.get(type(value), type(value).__name__)


def _check(spec, value):
    """`value` converted to the spec's type, or UserError."""
    kind = type(spec.default)
    if kind is float and type(value) is int:
        value = float(value)
    if type(value) is not kind:
        raise UserError(f'parameter {spec.name}: expected {_type_name(spec.default)}, got {value!r}')
    if kind is float and not math.isfinite(value):
        raise UserError(f'parameter {spec.name}: {value!r} is not a finite number')
    cuda_index = spec.name == 'device' and value.startswith('cuda:') and value[5:].isdigit()
    if spec.choices is not None and value not in spec.choices and not cuda_index:
        raise UserError(f'parameter {spec.name}: {value!r} is not one of {", ".join(spec.choices)}')
    if spec.minimum is not None:
        low = value <= spec.minimum if spec.exclusive else value < spec.minimum
        if low:
            bound = '>' if spec.exclusive else '>='
            raise UserError(f'parameter {spec.name}: {value!r} must be {bound} {spec.minimum:g}')
    if spec.name.endswith('_topic') and not value.strip():
        raise UserError(f'parameter {spec.name}: empty topic name')
    return value


def validate(values):
    """NodeConfig from {name: value} (missing names take their defaults); UserError for a bad value."""
    unknown = sorted(set(values) - set(SPECS))
    if unknown:
        raise UserError(f'unknown parameter {unknown[0]}')
    checked = {spec.name: _check(spec, values.get(spec.name, spec.default)) for spec in PARAMETERS}
    if checked['min_range'] >= checked['max_range']:
        raise UserError(f"parameter min_range: {checked['min_range']:g} must be below max_range "
                        f"{checked['max_range']:g}")
    if checked['mode'] == 'pair' and checked['source_topic'] == checked['target_topic']:
        raise UserError(f"parameters source_topic and target_topic are both {checked['source_topic']!r}")
    return NodeConfig(**checked)


def help_text():
    """The parameter table printed by `register_node --help`."""
    lines = ['parameters (--ros-args -p name:=value, or --params-file config/register_node.yaml):']
    for spec in PARAMETERS:
        default = repr(spec.default) if isinstance(spec.default, str) else str(spec.default).lower() \
            if isinstance(spec.default, bool) else spec.default
        lines.append(f'  {spec.name} (default {default}): {spec.description}')
    return '\n'.join(lines)

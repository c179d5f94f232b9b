"""The parameters of `register_node` (pure Python, no rclpy): the node's own settings (NodeSettings) and every
scalar setting of RegistrarConfig under its nested name (`refine.method`, `search.headings`, ...).

`PARAMETERS` is the single list the node declares, `--help` prints and `config/register_node.yaml` holds (see
`yaml_text`). `validate(values)` turns a {name: value} dict into a NodeConfig or raises UserError in one line.
"""
import argparse
from dataclasses import MISSING, dataclass, fields

from ptt_ros.errors import UserError
from ptt_ros.odometry import KEYFRAME_ANGLE, KEYFRAME_DISTANCE, RECOVERY_HEADINGS, RECOVERY_KEYFRAMES
from ptt_ros.registrar.config import SECTIONS, RegistrarConfig, check_value, setting


@dataclass(frozen=True)
class NodeSettings:
    mode: str = setting('sequence', "'sequence': odometry from input_topic; 'pair': register each source_topic "
                                    "cloud to the target_topic cloud with the nearest stamp",
                        choices=('sequence', 'pair'))
    input_topic: str = setting('/points', 'sequence mode: the LiDAR PointCloud2 topic')
    source_topic: str = setting('/source/points', 'pair mode: PointCloud2 topic of the clouds to align')
    target_topic: str = setting('/target/points', 'pair mode: PointCloud2 topic of the clouds to align to')
    max_time_diff: float = setting(0.05, 'pair mode: largest stamp difference (s) between a matched source and '
                                         'target', minimum=0.0, exclusive=True)
    odom_frame: str = setting('odom', 'sequence mode: world frame of the odometry (the first scan, or the scan '
                                      'after ~/reset)')
    base_frame: str = setting('', "sequence mode: child frame of the odometry; '' uses the clouds' frame_id (the "
                                  "pose is the LiDAR's)")
    threads: int = setting(1, 'torch threads for the network, per worker stage (on a small busy machine more '
                              'threads pay more in hand-offs than they gain)', minimum=1)
    min_points: int = setting(100, "scans with fewer finite points are skipped (counted as 'too_few_points')",
                              minimum=1)
    keyframe_distance: float = setting(KEYFRAME_DISTANCE, 'sequence mode: a scan this far (m) from the keyframe '
                                                          'becomes the keyframe; 0 with keyframe_angle 0 registers '
                                                          'scan to scan', minimum=0.0)
    keyframe_angle: float = setting(KEYFRAME_ANGLE, 'sequence mode: a scan rotated this much (rad) from the '
                                                    'keyframe becomes the keyframe', minimum=0.0)
    recovery_keyframes: int = setting(RECOVERY_KEYFRAMES, 'sequence mode: older keyframes held for a scan that does '
                                                          'not register to the last one (tried from the prediction, '
                                                          'then globally)', minimum=0)
    recovery_headings: int = setting(RECOVERY_HEADINGS, "sequence mode: such a scan then tries the network's global "
                                                        'mode at this many headings against the newest trusted '
                                                        'keyframe, before it falls back (0: off)', minimum=0)
    qos_reliability: str = setting('best_effort', "input QoS: 'best_effort' (sensor data, what drivers publish) "
                                                  "or 'reliable'", choices=('best_effort', 'reliable'))
    qos_depth: int = setting(50, 'input QoS history depth: scans held while the executor is busy (on a loaded '
                                 'machine it can wait over a second; best-effort scans past the depth are lost)',
                             minimum=1)
    queue_size: int = setting(1, 'scans waiting for each worker stage, answered in order; when full the oldest '
                                 'waiting one is dropped and counted. 1: the newest scan wins (the freshest pose '
                                 'when the node falls behind)', minimum=1)
    recovery_queue_size: int = setting(10, "sequence mode: while a scan takes the network's path (after a jump, a "
                                           'relocalisation, a recovery) this many scans wait for each stage instead '
                                           'and are answered in order, late, once it is done; 1: as queue_size',
                                       minimum=1)
    pipeline: bool = setting(True, 'sequence mode: prepare the next scan (preprocessing, backbone) while the '
                                   'current one is registered, so that a scan costs the slower stage, not both')
    prepare_process: bool = setting(True, 'with pipeline on the CPU: the preparing stage runs in a child process, '
                                          'so the two stages do not share one interpreter lock (false: a second '
                                          'thread); the node then grids half of each scan itself and runs GICP '
                                          'from the prior while the child runs the backbone; not started when '
                                          'prior first defers the backbone to the scans that need it')
    publish_tf: bool = setting(True, 'sequence mode: broadcast odom_frame -> base_frame on /tf (needs tf2_msgs); '
                                     'turn off where another node owns that transform')
    diagnostics_period: float = setting(1.0, 'seconds between /diagnostics messages', minimum=0.0, exclusive=True)


@dataclass(frozen=True)
class Spec:
    """One parameter: its name, default (which fixes its type), description and allowed values (or None)."""
    name: str
    default: object
    description: str
    choices: tuple = None
    minimum: float = None      # inclusive unless `exclusive`
    exclusive: bool = False

    @classmethod
    def of(cls, name, f):
        meta = f.metadata
        return cls(name, f.default, meta['help'], meta.get('choices'), meta.get('minimum'), meta.get('exclusive'))


def _registrar_specs():
    """Every scalar RegistrarConfig field as a Spec named 'section.field' (lists stay config-file settings)."""
    return tuple(Spec.of(f'{section}.{f.name}', f) for section, cls in SECTIONS.items() for f in fields(cls)
                 if f.default is not MISSING and not isinstance(f.default, tuple))


PARAMETERS = tuple(Spec.of(f.name, f) for f in fields(NodeSettings)) + _registrar_specs()
SPECS = {spec.name: spec for spec in PARAMETERS}


@dataclass(frozen=True)
class NodeConfig:
    """Validated parameter values: the node's own settings and the Registrar's configuration."""
    node: NodeSettings
    registrar: RegistrarConfig

    def value(self, name):
        """A parameter's value by its name in PARAMETERS."""
        if '.' in name:
            section, field = name.split('.', 1)
            return getattr(getattr(self.registrar, section), field)
        return getattr(self.node, name)


def validate(values):
    """NodeConfig from {name: value} (missing names take their defaults); UserError for a bad value."""
    unknown = sorted(set(values) - set(SPECS))
    if unknown:
        raise UserError(f'unknown parameter {unknown[0]}')
    checked = {}
    for spec in PARAMETERS:
        value = values.get(spec.name, spec.default)
        try:
            checked[spec.name] = check_value(spec.name, value, spec.default, vars(spec))
        except UserError as error:
            raise UserError(f'parameter {error}') from None
        if spec.name.endswith('_topic') and not checked[spec.name].strip():
            raise UserError(f'parameter {spec.name}: empty topic name')
    node = NodeSettings(**{k: v for k, v in checked.items() if '.' not in k})
    if node.mode == 'pair' and node.source_topic == node.target_topic:
        raise UserError(f"parameters source_topic and target_topic are both {node.source_topic!r}")
    registrar_values = {k: v for k, v in checked.items() if '.' in k}
    if node.mode == 'sequence':   # odometry registers one start per scan: the heading search is pair mode's
        registrar_values['search.headings'] = 0
    try:
        registrar = RegistrarConfig().with_values(registrar_values)
    except UserError as error:
        raise UserError(f'parameter {error}') from None
    return NodeConfig(node, registrar)


def help_text():
    """The parameter table printed by `register_node --help`."""
    lines = ['parameters (--ros-args -p name:=value, or --params-file config/register_node.yaml):']
    for spec in PARAMETERS:
        lines.append(f'  {spec.name} (default {_yaml_value(spec.default)}): {spec.description}')
    return '\n'.join(lines)


def _yaml_value(value):
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def yaml_text():
    """config/register_node.yaml: every parameter at its default, nested by section, each after its description."""
    import textwrap
    lines = ['# register_node parameters (ros__parameters format), generated from ptt_ros/ros/params.py by',
             '# `python -m ptt_ros.ros.params`; the values are the defaults, `register_node --help` lists them too.',
             'register_node:', '  ros__parameters:']
    section = None
    for spec in PARAMETERS:
        head, _, name = spec.name.rpartition('.')
        indent = '    ' + ('  ' if head else '')
        if head and head != section:
            lines.append(f'    {head}:')
        section = head
        lines += textwrap.wrap(spec.description, 116 - len(indent), break_on_hyphens=False,
                               initial_indent=indent + '# ',
                               subsequent_indent=indent + '# ')
        lines.append(f'{indent}{name}: {_yaml_value(spec.default)}')
    return '\n'.join(lines) + '\n'


def command_line_parser(prog: str) -> argparse.ArgumentParser:
    """The node's --help: what it does, every parameter (help_text), its topics and service."""
    return argparse.ArgumentParser(
        prog=prog, formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Register LiDAR scans with the Point Tree Transformer: odometry from one PointCloud2 topic '
                    '(mode sequence) or the transform between two (mode pair).',
        usage=f'{prog} [-h] [--ros-args -p name:=value ... | --params-file FILE]',
        epilog=help_text() + '\n\npublishes: ~/transform, ~/odometry, ~/overlap, /diagnostics, /tf; '
               'service: ~/reset (std_srvs/Trigger)\nlarge clouds over DDS: export '
               'FASTRTPS_DEFAULT_PROFILES_FILE=<share>/ptt_ros/config/fastdds_large_data.xml')


if __name__ == '__main__':
    print(yaml_text(), end='')

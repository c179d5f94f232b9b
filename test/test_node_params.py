"""register_node parameters: validation, the shipped YAML, --help, and bad values ending the node in one line."""
import subprocess
import sys

import pytest
import yaml

from node_harness import ROOT, large_data_env, node_command, ros_args
from ptt_ros.errors import UserError
from ptt_ros.registrar.config import RegistrarConfig
from ptt_ros.ros.params import PARAMETERS, SPECS, validate


def flatten(values, prefix=''):
    """A params file's nested mapping as ROS 2 reads it: {'refine': {'method': x}} -> {'refine.method': x}."""
    flat = {}
    for key, value in values.items():
        if isinstance(value, dict):
            flat.update(flatten(value, f'{prefix}{key}.'))
        else:
            flat[f'{prefix}{key}'] = value
    return flat


def test_the_node_defaults_the_yaml_and_the_registrar_config_agree():
    config = validate({})
    shipped = yaml.safe_load((ROOT / 'config' / 'register_node.yaml').read_text())
    values = flatten(shipped['register_node']['ros__parameters'])
    assert list(values) == [spec.name for spec in PARAMETERS]
    for spec in PARAMETERS:
        assert values[spec.name] == spec.default == config.value(spec.name), spec.name
    assert validate(values) == config
    # every scalar registrar setting is a node parameter, with the configuration's own default
    defaults = RegistrarConfig().to_dict()
    scalars = {f'{s}.{k}': v for s, fields in defaults.items() for k, v in fields.items() if not isinstance(v, list)}
    assert {name: SPECS[name].default for name in scalars} == scalars
    assert config.registrar == RegistrarConfig()


def test_issue_names_are_all_declared():
    names = ('mode input_topic source_topic target_topic max_time_diff odom_frame base_frame network.weights '
             'network.device refine.method preprocess.voxel_size preprocess.min_range preprocess.max_range '
             'preprocess.max_points keyframe_distance keyframe_angle qos_reliability publish_tf').split()
    assert set(names) <= set(SPECS)
    assert all(spec.description for spec in PARAMETERS)


@pytest.mark.parametrize('values, words', [
    ({'network.device': 'gpu'}, "parameter network.device: 'gpu' is not one of cpu, cuda, auto"),
    ({'mode': 'odometry'}, 'parameter mode'),
    ({'refine.method': 'icp'}, 'parameter refine.method'),
    ({'preprocess.voxel_size': -0.1}, 'preprocess.voxel_size: -0.1 must be >= 0'),
    ({'preprocess.voxel_size': 'abc'}, "preprocess.voxel_size: expected a double, got 'abc'"),
    ({'preprocess.max_points': 2.5}, 'preprocess.max_points: expected an integer'),
    ({'preprocess.max_points': 10}, 'preprocess.max_points: 10 must be >= 100'),
    ({'publish_tf': 1}, 'publish_tf: expected a bool'),
    ({'preprocess.min_range': 50.0, 'preprocess.max_range': 40.0}, 'min_range 50 must be below'),
    ({'keyframe_angle': float('nan')}, 'not a finite number'),
    ({'input_topic': ' '}, 'empty topic'),
    ({'qos_reliability': 'reliable ', }, 'qos_reliability'),
    ({'mode': 'pair', 'source_topic': '/a', 'target_topic': '/a'}, 'both'),
    ({'voxel_size': 0.2}, 'unknown parameter voxel_size'),
])
def test_bad_values_raise_one_line_user_errors(values, words):
    with pytest.raises(UserError, match=words.replace('(', r'\(')) as error:
        validate(values)
    assert '\n' not in str(error.value)


def test_integers_are_accepted_for_doubles_and_cuda_index_for_device():
    config = validate({'preprocess.voxel_size': 1, 'network.device': 'cuda:1'})
    voxel = config.registrar.preprocess.voxel_size
    assert voxel == 1.0 and type(voxel) is float and config.registrar.network.device == 'cuda:1'
    # the heading search is pair mode's: sequence mode registers one start per scan
    assert validate({'search.headings': 24}).registrar.search.headings == 0
    assert validate({'mode': 'pair', 'search.headings': 24}).registrar.search.headings == 24


@pytest.mark.slow
@pytest.mark.parametrize('command', [node_command(), [sys.executable, '-m', 'ptt_ros.ros.node']])
def test_help_prints_usage_and_exits_zero(command):
    result = subprocess.run(command + ['--help'], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('usage: register_node')
    assert 'keyframe_distance' in result.stdout and 'FASTRTPS_DEFAULT_PROFILES_FILE' in result.stdout


@pytest.mark.parametrize('parameters, words', [
    ({'network.device': 'tpu'}, "parameter network.device: 'tpu' is not one of cpu, cuda, auto"),
    ({'network.weights': '/nonexistent/ptt.pt'}, 'weights file /nonexistent/ptt.pt does not exist'),
    ({'preprocess.voxel_size': 'abc'}, "parameter preprocess.voxel_size: expected a double, got 'abc'"),
])
@pytest.mark.slow
def test_bad_parameters_end_the_node_with_one_line(parameters, words, ros_domain_env):
    result = subprocess.run(node_command() + ros_args(parameters), capture_output=True, text=True, timeout=120,
                            env=large_data_env(ros_domain_env), cwd=ROOT)
    assert result.returncode == 2, result.stdout + result.stderr
    assert f'register_node: error: {words}' in result.stderr
    assert 'Traceback' not in result.stderr

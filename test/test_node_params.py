"""register_node parameters: validation, the shipped YAML, --help, and bad values ending the node in one line."""
import subprocess
import sys

import pytest
import yaml

from node_harness import ROOT, large_data_env, node_command, ros_args
from ptt_ros.errors import UserError
from ptt_ros.ros.params import PARAMETERS, SPECS, help_text, validate


def test_defaults_validate_and_the_yaml_mirrors_them():
    config = validate({})
    shipped = yaml.safe_load((ROOT / 'config' / 'register_node.yaml').read_text())
    values = shipped['register_node']['ros__parameters']
    assert list(values) == [spec.name for spec in PARAMETERS]
    for spec in PARAMETERS:
        assert values[spec.name] == spec.default == getattr(config, spec.name), spec.name
    assert validate(values) == config


def test_issue_names_are_all_declared():
    names = ('mode input_topic source_topic target_topic max_time_diff odom_frame base_frame weights device refine '
             'voxel_size min_range max_range max_points keyframe_distance keyframe_angle qos_reliability '
             'publish_tf').split()
    assert set(names) <= set(SPECS)
    assert all(spec.description for spec in PARAMETERS)


@pytest.mark.parametrize('values, words', [
    ({'device': 'gpu'}, "parameter device: 'gpu' is not one of cpu, cuda, auto"),
    ({'mode': 'odometry'}, 'parameter mode'),
    ({'refine': 'icp'}, 'parameter refine'),
    ({'voxel_size': 0.0}, 'voxel_size: 0.0 must be > 0'),
    ({'voxel_size': 'abc'}, "voxel_size: expected a double, got 'abc'"),
    ({'max_points': 2.5}, 'max_points: expected an integer'),
    ({'max_points': 10}, 'max_points: 10 must be >= 100'),
    ({'publish_tf': 1}, 'publish_tf: expected a bool'),
    ({'min_range': 50.0, 'max_range': 40.0}, 'min_range: 50 must be below max_range 40'),
    ({'keyframe_angle': float('nan')}, 'not a finite number'),
    ({'input_topic': ' '}, 'empty topic'),
    ({'qos_reliability': 'reliable ', }, 'qos_reliability'),
    ({'mode': 'pair', 'source_topic': '/a', 'target_topic': '/a'}, 'both'),
    ({'voxelsize': 0.2}, 'unknown parameter voxelsize'),
])
def test_bad_values_raise_one_line_user_errors(values, words):
    with pytest.raises(UserError, match=words.replace('(', r'\(')) as error:
        validate(values)
    assert '\n' not in str(error.value)


def test_integers_are_accepted_for_doubles_and_cuda_index_for_device():
    config = validate({'voxel_size': 1, 'device': 'cuda:1'})
    assert config.voxel_size == 1.0 and type(config.voxel_size) is float and config.device == 'cuda:1'
    assert config.registrar_options()['weights'] is None
    assert config.registrar_options()['restarts'] is False
    assert validate({'restarts': True}).registrar_options()['restarts'] is True


def test_help_lists_every_parameter():
    text = help_text()
    assert all(f'  {spec.name} (default' in text for spec in PARAMETERS)


@pytest.mark.parametrize('command', [node_command(), [sys.executable, '-m', 'ptt_ros.ros.node']])
def test_help_prints_usage_and_exits_zero(command):
    result = subprocess.run(command + ['--help'], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('usage: register_node')
    assert 'keyframe_distance' in result.stdout and 'FASTRTPS_DEFAULT_PROFILES_FILE' in result.stdout


@pytest.mark.parametrize('parameters, words', [
    ({'device': 'tpu'}, "parameter device: 'tpu' is not one of cpu, cuda, auto"),
    ({'weights': '/nonexistent/ptt.pt'}, 'weights file /nonexistent/ptt.pt does not exist'),
    ({'voxel_size': 'abc'}, "parameter voxel_size: expected a double, got 'abc'"),
])
def test_bad_parameters_end_the_node_with_one_line(parameters, words, ros_domain_env):
    result = subprocess.run(node_command() + ros_args(parameters), capture_output=True, text=True, timeout=120,
                            env=large_data_env(ros_domain_env), cwd=ROOT)
    assert result.returncode == 2, result.stdout + result.stderr
    assert f'register_node: error: {words}' in result.stderr
    assert 'Traceback' not in result.stderr

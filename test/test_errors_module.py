"""The CLI turns user mistakes into one-line errors."""
import subprocess
import sys


def test_unknown_subcommand_exits_nonzero():
    result = subprocess.run([sys.executable, '-m', 'ptt_ros.cli', 'no-such-command'], capture_output=True, text=True)
    assert result.returncode != 0
    assert 'Traceback' not in result.stderr


def test_help_lists_commands():
    result = subprocess.run([sys.executable, '-m', 'ptt_ros.cli', '--help'], capture_output=True, text=True)
    assert result.returncode == 0
    for name in ('sim', 'eval', 'train', 'demo'):
        assert name in result.stdout

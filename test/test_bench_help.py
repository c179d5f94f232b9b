"""Every bench script the README names starts and prints its usage: a broken import or help text fails here rather
than in the middle of a long measurement."""
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow   # a few seconds a script: `pytest -m "not slow"` leaves it out

BENCH = Path(__file__).resolve().parents[1] / 'bench'
SCRIPTS = sorted(p for p in BENCH.glob('*.py') if "__name__ == '__main__'" in p.read_text())


def test_the_benches_are_found():
    assert {'confidence.py', 'long_range.py', 'chain_spacing.py', 'registration_targets.py'} <= {p.name for p in SCRIPTS}


@pytest.mark.parametrize('script', SCRIPTS, ids=lambda p: p.name)
def test_a_bench_prints_its_usage(script):
    result = subprocess.run([sys.executable, str(script), '--help'], capture_output=True, text=True, timeout=120,
                            cwd=BENCH.parent)
    assert result.returncode == 0, result.stderr[-2000:]
    assert 'usage' in result.stdout.lower()


WITH_SETTINGS = sorted(p for p in SCRIPTS if "'--set'" in p.read_text())


def test_the_benches_with_settings_are_found():
    assert {'indoor_sets.py', 'stage_costs.py', 'setting_sweep.py'} <= {p.name for p in WITH_SETTINGS}


@pytest.mark.parametrize('script', WITH_SETTINGS, ids=lambda p: p.name)
def test_a_bad_setting_is_a_one_line_error(script):
    extra = ['--setting', 'search.headings', '--values', '1'] if script.name == 'setting_sweep.py' else []
    result = subprocess.run([sys.executable, str(script), '--set', 'nonsense.field=1', *extra], capture_output=True,
                            text=True, timeout=300, cwd=BENCH.parent)
    assert result.returncode != 0
    assert "unknown registrar setting 'nonsense.field'" in result.stderr and 'Traceback' not in result.stderr, \
        result.stderr[-2000:]

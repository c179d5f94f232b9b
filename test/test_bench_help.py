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

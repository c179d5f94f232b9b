"""Where the package's own files live, in a source checkout and in a colcon install."""
import os
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parent


def share_dir() -> Path:
    """The folder holding config/ and weights/: the source tree, or share/ptt_ros of an install."""
    source = PACKAGE_ROOT.parent
    if (source / 'config').is_dir() and (source / 'package.xml').is_file():
        return source
    # colcon install: <prefix>/lib/python3.x/site-packages/ptt_ros -> <prefix>/share/ptt_ros
    for parent in PACKAGE_ROOT.parents:
        candidate = parent / 'share' / 'ptt_ros'
        if candidate.is_dir():
            return candidate
    return source


def config_dir() -> Path:
    return share_dir() / 'config'


def weights_dir() -> Path:
    return share_dir() / 'weights'


def shared_data_dir() -> Path:
    """../shared/data beside the checkout (tests and benchmarks only); PTT_SHARED_DATA overrides it."""
    env = os.environ.get('PTT_SHARED_DATA')
    if env:
        return Path(env)
    return PACKAGE_ROOT.parent.parent / 'shared' / 'data'

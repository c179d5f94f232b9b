"""ptt_ros: LiDAR registration with the Point Tree Transformer.

`from ptt_ros import Registrar` is the one entry point every tool uses; it is imported lazily so that
`import ptt_ros.model` stays light (no rclpy, no Open3D).
"""

import os

# OpenMP threads that spin while waiting make torch many times slower on a busy 2-core machine (one network pass:
# ~3 s spinning vs ~0.1 s passive, measured here); a user's own setting wins. Only effective before torch loads.
os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')

__all__ = ['Registrar', 'RegistrationResult']


def __getattr__(name):
    if name in __all__:
        from ptt_ros import registration
        return getattr(registration, name)
    raise AttributeError(name)

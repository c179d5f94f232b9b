"""ptt_ros: LiDAR registration with the Point Tree Transformer.

`from ptt_ros import Registrar` is the one entry point every tool uses; it is imported lazily so that
`import ptt_ros.model` stays light (no rclpy, no Open3D).
"""

import os

# OpenMP threads that spin while waiting make torch many times slower on a busy 2-core machine (one network pass:
# ~3 s spinning vs ~0.1 s passive, measured here); a user's own setting wins. Only effective before torch loads.
os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')


def _numpy_blas_on_one_thread():
    """numpy's OpenBLAS keeps its worker threads spinning for a while after each call, and those took the second
    core from torch and pykdtree: the fine matcher's first-stage weights of a KITTI-size scan took 33 ms instead of
    12 ms, and the whole pair 310-365 ms instead of 235-260 ms (session 10). numpy's products here are (N, 3) x
    (3, 3), for which one thread is plenty. A user's own OPENBLAS_NUM_THREADS wins."""
    if 'OPENBLAS_NUM_THREADS' in os.environ:
        return
    os.environ['OPENBLAS_NUM_THREADS'] = '1'   # for an OpenBLAS that loads later (scipy's)
    import numpy  # noqa: F401
    from threadpoolctl import threadpool_limits
    threadpool_limits(1, user_api='blas')      # numpy's, when it loaded before this module


_numpy_blas_on_one_thread()

__all__ = ['Registrar', 'RegistrationResult']


def __getattr__(name):
    if name in __all__:
        from ptt_ros import registration
        return getattr(registration, name)
    raise AttributeError(name)

"""ptt_ros: LiDAR registration with the Point Tree Transformer.

`from ptt_ros import Registrar, RegistrarConfig, RegistrationResult, ScanOdometry` (imported lazily, so that
`import ptt_ros.model` stays light: no rclpy, no Open3D).

Importing ptt_ros has two side effects, both because waiting threads that spin take the second core from the
work on small machines, and both skipped where the user set the variable: `OMP_WAIT_POLICY=PASSIVE` (torch's
OpenMP; effective only before torch loads) and numpy's OpenBLAS on one thread (`OPENBLAS_NUM_THREADS=1`; numpy's
products here are (N, 3) x (3, 3), for which one thread is plenty).
"""

import os

os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')


def _numpy_blas_on_one_thread():
    if 'OPENBLAS_NUM_THREADS' in os.environ:
        return
    os.environ['OPENBLAS_NUM_THREADS'] = '1'   # for an OpenBLAS that loads later (scipy's)
    import numpy  # noqa: F401
    from threadpoolctl import threadpool_limits
    threadpool_limits(1, user_api='blas')      # numpy's, when it loaded before this module


_numpy_blas_on_one_thread()

_EXPORTS = dict(Registrar='ptt_ros.registrar.registrar', RegistrarConfig='ptt_ros.registrar.config',
                RegistrationResult='ptt_ros.registrar.result', ScanOdometry='ptt_ros.odometry')
__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        import importlib
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(name)

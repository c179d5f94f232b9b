"""The registration runtime, one stage a module: config, preprocess, scan, estimate, local, scoring, search,
fine, landmarks, refine, gates, result, and registrar (the pipeline). Importing this package loads no torch; the
Registrar does (`from ptt_ros.registrar.registrar import Registrar`, or `from ptt_ros import Registrar`)."""
from ptt_ros.registrar.config import RegistrarConfig
from ptt_ros.registrar.result import RegistrationResult

__all__ = ['RegistrarConfig', 'RegistrationResult', 'Registrar']


def __getattr__(name):
    if name == 'Registrar':
        from ptt_ros.registrar.registrar import Registrar
        return Registrar
    raise AttributeError(name)

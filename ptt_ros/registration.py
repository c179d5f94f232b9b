"""Deprecated module path: the runtime lives in `ptt_ros.registrar` (import `Registrar` from `ptt_ros`)."""
import warnings

from ptt_ros.registrar.registrar import Registrar  # noqa: F401
from ptt_ros.registrar.result import RegistrationResult  # noqa: F401
from ptt_ros.registrar.scan import PreparedScan  # noqa: F401

warnings.warn('ptt_ros.registration is deprecated: use `from ptt_ros import Registrar, RegistrationResult`',
              DeprecationWarning, stacklevel=2)

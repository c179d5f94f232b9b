"""The Point Tree Transformer as an evaluation method (`ptt`, `ptt+gicp`), through `ptt_ros.registration.Registrar`.

Scan to previous scan with no initial guess; each scan is prepared once (backbone features cached) and serves as
the source once and the target once. `flagged` = the Registrar's quality gates rejected the result, or the scan
had too few points to register.
"""
import time

import numpy as np

from ptt_ros.errors import UserError
from ptt_ros.evaluation.methods import Step


class PttMethod:
    def __init__(self, refine='gicp', weights=None, device='auto', restarts=False):
        try:
            from ptt_ros.registration import Registrar
        except ImportError as err:
            raise UserError(f'methods ptt and ptt+gicp need ptt_ros.registration, which cannot be imported here '
                            f'({err}); evaluate gicp or kiss-icp instead') from None
        self.name = 'ptt+gicp' if refine == 'gicp' else 'ptt'
        self.registrar = Registrar.from_pretrained(weights=weights, device=device, refine=refine, restarts=restarts)
        self.reset()

    def reset(self):
        self._previous = None

    def step(self, points, stamp_s=None):
        start = time.perf_counter()
        try:
            current = self.registrar.prepare(points)
        except ValueError:  # too few points after preprocessing: flag it, keep the last good scan as target
            # (identity here puts this frame at the last good pose, so the next relative, registered to that
            # scan, still chains correctly)
            return Step(np.eye(4), True, (time.perf_counter() - start) * 1e3)
        previous, self._previous = self._previous, current
        if previous is None:
            return Step(np.eye(4), False, (time.perf_counter() - start) * 1e3)
        result = self.registrar.register_prepared(current, previous)
        return Step(np.asarray(result.transform, dtype=np.float64), not bool(result.success),
                    (time.perf_counter() - start) * 1e3)

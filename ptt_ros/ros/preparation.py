"""register_node's pipelining: `Registrar.prepare` in a child process: the scan being prepared and the scan being registered then run on two
cores without sharing one interpreter lock.

Why a process and not a thread: the network's forward pass is thousands of small torch calls, and small_gicp
holds the interpreter lock while it works, so two Python threads mostly wait for each other (2 cores, 40
simulated HDL-64E scans at 10 Hz, prepare and register on two threads, no ROS: the network stage took 70-91 ms a
scan against 38-46 ms alone, and latency 185-580 ms).

The child is `python -m ptt_ros.ros.preparation READ_FD WRITE_FD` (a fresh interpreter, so it neither re-runs the
caller's main module nor inherits its threads). It sends back only what registration needs (the superpoint tree,
backbone features, first-stage points), never the backbone pyramid, as plain numpy arrays. The two processes
share each scan's preprocessing: the child grids the half with x >= 0 while the caller grids the other
(registrar.preprocess.split_halves), and the child sends the preprocessed points back before it runs the backbone,
so that the caller can start GICP from its prior meanwhile.
"""
import os
import signal
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection

import numpy as np

from ptt_ros.registrar.preprocess import grid_half, merge_halves, split_halves


class PreparationError(RuntimeError):
    """The child process failed or is gone."""


class OtherScale(Exception):
    """The scan takes another scale than the child's grids (registrar/scale.py): the caller prepares it itself,
    from the raw points, at `scale`."""

    def __init__(self, scale: float):
        super().__init__(f'the scan takes scale {scale:g}')
        self.scale = scale


class PreparationProcess:
    """One child process that runs `Registrar.prepare` under RegistrarConfig `config` (the child loads the same
    weights, on the CPU). `prepare(points)` blocks the
    calling thread, not the interpreter. Raises ValueError as Registrar.prepare does (too few points), and
    PreparationError when the child fails.
    """

    def __init__(self, config, torch_threads: int = 1, device='cpu'):
        self._device = device
        self._lock = threading.Lock()
        from ptt_ros.registrar.scale import scaled
        self._pre = scaled(config, config.preprocess.scale or 1.0).preprocess   # the child's grid, as its Registrar's
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        for fd in (to_child_w, from_child_w):
            _widen_pipe(fd)
        # the child imports this very package, wherever the parent found it
        package_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [package_root, os.environ.get('PYTHONPATH')])))
        self._process = subprocess.Popen(
            [sys.executable, '-m', 'ptt_ros.ros.preparation', str(to_child_r), str(from_child_w)],
            pass_fds=(to_child_r, from_child_w), stdin=subprocess.DEVNULL, env=env,
            start_new_session=True)   # Ctrl-C in a terminal is the parent's to handle: it closes the child
        os.close(to_child_r)
        os.close(from_child_w)
        self._send = Connection(to_child_w, readable=False)
        self._receive = Connection(from_child_r, writable=False)
        try:
            self._call('start', (config.to_dict(), torch_threads))
        except PreparationError:
            self.close()
            raise

    def _call(self, kind, payload, on_points=None, then=None):
        """One request. then, optional: computed here once the request is sent, and sent after it as ('half',
        value) (None when it failed; the child then answers with an error). The child's early ('points',
        preprocessed points) message goes to on_points."""
        with self._lock:
            try:
                self._send.send((kind, payload))
                if then is not None:
                    try:
                        extra = then()
                    except BaseException:
                        self._send.send(('half', None))
                        self._receive.recv()   # the child's error reply: the next call must not get it
                        raise
                    self._send.send(('half', extra))
                status, value = self._receive.recv()
                if status == 'points':
                    try:
                        if on_points is not None:
                            on_points(value)
                    finally:   # the reply must be read whatever the callback did, or the next call gets it
                        status, value = self._receive.recv()
            except (EOFError, OSError) as error:
                raise PreparationError(f'the preparation process is gone (exit code {self._process.poll()})') \
                    from error
        if status == 'ValueError':
            raise ValueError(value)
        if status == 'rescale':
            raise OtherScale(value)
        if status != 'ok':
            raise PreparationError(f'preparation process: {status}: {value}')
        return value

    def prepare(self, points: np.ndarray, on_points=None):
        """points (N, >=3) float -> PreparedScan, as Registrar.prepare (without the backbone pyramid); on_points is
        called in this thread with the preprocessed points while the child goes on with the backbone. Raises
        OtherScale, with preprocess.scale 0, for a scan that takes another scale than 1 (only the raw points can be
        gridded finer)."""
        # the child grids the half with x >= 0 while this thread grids the other
        west, east = split_halves(points)
        return _rebuild(self._call('prepare', east, on_points, then=lambda: grid_half(west, self._pre)),
                        self._device)

    def close(self):
        for connection in (self._send, self._receive):
            connection.close()
        try:
            self._process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()


def _widen_pipe(fd):
    """Lets a pipe hold up to 1 MB (Linux; the largest size unprivileged processes may set by default): a scan's
    1.4 MB of points then crosses in two writes, not 22 hand-overs of 64 KB (the hand-over before the child's early
    reply: 2.1 ms a simulated HDL-64E scan, 3.7 ms with the default size)."""
    try:
        import fcntl
        fcntl.fcntl(fd, getattr(fcntl, 'F_SETPIPE_SZ', 1031), 1 << 20)
    except (ImportError, OSError):   # another OS, or a lower limit: the default size still works
        pass


def _arrays(prepared) -> dict:
    """What the parent needs of a PreparedScan, as numpy arrays."""
    scan, tree = prepared.scan, prepared.scan.tree
    listed = lambda xs: [None if x is None else x.numpy() for x in xs]  # noqa: E731
    return dict(points=prepared.points, feats=prepared.feats.numpy(), timings_ms=prepared.timings_ms,
                scale=prepared.scale,
                first_points=scan.first_points.numpy(), dense_of_first=scan.dense_of_first.numpy(),
                coords=listed(tree.coords), parent=listed(tree.parent), children=listed(tree.children),
                voxel=list(tree.voxel), order=tree.order.numpy(), local=prepared.local)


def _rebuild(arrays, device):
    """The child's arrays as a PreparedScan on `device`; its pyramid holds only the first-stage points."""
    # torch is imported here, not at the top: register_node imports this module before it sets OMP_WAIT_POLICY,
    # which must happen before torch loads
    import torch
    from ptt_ros.model.network import ScanInput
    from ptt_ros.model.pyramid import Pyramid
    from ptt_ros.model.tree import Tree
    from ptt_ros.registrar.scan import PreparedScan
    tensor = lambda x: None if x is None else torch.from_numpy(x).to(device)  # noqa: E731
    listed = lambda xs: [tensor(x) for x in xs]  # noqa: E731
    tree = Tree(listed(arrays['coords']), listed(arrays['parent']), listed(arrays['children']),
                arrays['voxel'], tensor(arrays['order']))
    pyramid = Pyramid([tensor(arrays['first_points'])], [], [], [], [], [])
    scan = ScanInput(pyramid, tree, tensor(arrays['dense_of_first']))
    return PreparedScan(arrays['points'], scan, tensor(arrays['feats']), arrays['timings_ms'], _local=arrays['local'],
                        scale=arrays['scale'])


def _serve(read_fd: int, write_fd: int):
    """The child's loop: ('start', (RegistrarConfig.to_dict(), torch threads)) once, then ('prepare', east half of a scan) and ('half',
    the caller's grid of the west half) until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    receive, send = Connection(read_fd, writable=False), Connection(write_fd, readable=False)
    registrar = None
    while True:
        try:
            kind, payload = receive.recv()
        except (EOFError, OSError):
            return
        try:
            if kind == 'start':
                import torch
                from ptt_ros.registrar.config import RegistrarConfig
                from ptt_ros.registrar.registrar import Registrar
                config, threads = payload
                torch.set_num_threads(threads)
                registrar = Registrar.from_config(RegistrarConfig.from_dict(config), device='cpu')
                reply = ('ok', None)
            else:   # 'prepare': payload is the half of the scan with x >= 0; the caller's grid of the other follows
                started = time.perf_counter()
                try:
                    east = grid_half(payload, registrar.config.preprocess)
                finally:   # read whatever happened, so that the next request is a request
                    _, west = receive.recv()
                if west is None:
                    raise RuntimeError('the caller could not preprocess its half of the scan')
                xyz = merge_halves(west, east, registrar.config.preprocess)
                scale = registrar.scale_of(xyz)
                if scale != registrar.scale:
                    send.send(('rescale', scale))
                    continue
                scan, timings = registrar.network_input(xyz, started)
                send.send(('points', xyz))   # the caller's early GICP runs while this process runs the backbone
                reply = ('ok', _arrays(registrar.embed(xyz, scan, timings)))
        except ValueError as error:
            reply = ('ValueError', str(error))
        except Exception as error:  # the parent decides; this process only reports
            reply = (type(error).__name__, str(error))
        try:
            send.send(reply)
        except (BrokenPipeError, OSError):
            return


if __name__ == '__main__':
    _serve(int(sys.argv[1]), int(sys.argv[2]))

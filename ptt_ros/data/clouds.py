"""Point cloud files: PCD (ASCII, binary; binary_compressed through Open3D), PLY (ASCII, binary), KITTI .bin (float32
x, y, z, intensity), .npy / .npz ((N, >=3) arrays); and one PointCloud2 message of a bag, named BAG:TOPIC:INDEX.

PCD and PLY are parsed here with numpy: it keeps the intensity field, names what is wrong with a file in one line,
and spares the Open3D import (about a second) on the command line.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ptt_ros.data.cloud_formats import _pcd_header, _read_pcd, _read_ply, _write_pcd, _write_ply
from ptt_ros.errors import UserError

FORMATS = ('.pcd', '.ply', '.bin', '.npy', '.npz')
NPZ_KEYS = ('points', 'xyz', 'cloud', 'pc')


@dataclass(frozen=True)
class CloudSource:
    """Where a cloud came from: a file (path, its format '.pcd', ...) or a bag message (bag path, topic, index)."""
    text: str
    path: Path
    format: str            # one of FORMATS, or 'bag'
    topic: str = None
    index: int = None


def read_cloud(path) -> np.ndarray:
    """A cloud file -> (N, 3) float32, or (N, 4) with the intensity where the file has one; non-finite points
    dropped."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f'{path}: no such file' if not path.exists() else f'{path}: not a file')
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise UserError(f'{path}: unknown point cloud format {suffix!r} ({", ".join(FORMATS)})')
    try:
        points = _READERS[suffix](path)
    except UserError:
        raise
    except (OSError, ValueError, KeyError, EOFError) as err:   # numpy's and zipfile's ways of saying "not this"
        raise UserError(f'{path}: unreadable {suffix} file ({_one_line(err)})') from None
    points = np.asarray(points, dtype=np.float32)
    return points[np.isfinite(points[:, :3]).all(axis=1)]


def read_cloud_source(text):
    """A cloud named on the command line: a file, or BAG:TOPIC:INDEX (TOPIC empty: the bag's only PointCloud2
    topic; INDEX from 0, negative from the end) -> ((N, 3 or 4) float32 finite points, CloudSource)."""
    source = parse_cloud_source(text)
    points = read_cloud(source.path) if source.format != 'bag' else _read_bag_message(source)
    if len(points) == 0:
        raise UserError(f'{text}: no finite points')
    return points, source


def parse_cloud_source(text) -> CloudSource:
    """CloudSource of a file path or BAG:TOPIC:INDEX; the file itself is not read yet."""
    text = str(text)
    path = Path(text)
    if path.exists() or text.count(':') < 2:
        return CloudSource(text, path, path.suffix.lower())
    bag, topic, index = text.rsplit(':', 2)
    try:
        index = int(index)
    except ValueError:
        raise UserError(f'{text}: BAG:TOPIC:INDEX needs a whole-number INDEX, got {index!r}') from None
    if not Path(bag).exists():
        raise UserError(f'{text}: no such file, nor a bag {bag}')
    return CloudSource(text, Path(bag), 'bag', topic, index)


def _read_bag_message(source: CloudSource) -> np.ndarray:
    from ptt_ros.bag.reader import BagReader
    with BagReader(source.path) as bag:
        topic = source.topic or bag.default_cloud_topic()
        count = bag.require_topic(topic, ('sensor_msgs/msg/PointCloud2',)).count
        index = source.index + count if source.index < 0 else source.index
        if not 0 <= index < count:
            raise UserError(f'{source.text}: index {source.index} is out of range, {topic} has {count} messages')
        for k, (_, points) in enumerate(bag.clouds(topic)):
            if k == index:
                return points
    raise UserError(f'{source.text}: the bag ended before message {index} of {topic}')


def write_cloud(path, points, like=None):
    """Writes (N, 3 or 4) points in the format of `path`'s suffix (.pcd keeps the ASCII or binary encoding of the
    .pcd file `like`, binary by default). OSError becomes UserError."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise UserError(f'{path}: unknown point cloud format {suffix!r} ({", ".join(FORMATS)})')
    points = np.asarray(points, dtype=np.float32)
    try:
        if suffix == '.pcd':
            ascii_data = like is not None and Path(like).suffix.lower() == '.pcd' and \
                _pcd_header(Path(like).read_bytes())[1] == 'ascii'
            _write_pcd(path, points, ascii_data)
        elif suffix == '.ply':
            _write_ply(path, points)
        elif suffix == '.bin':
            xyzi = np.zeros((len(points), 4), dtype=np.float32)
            xyzi[:, :points.shape[1]] = points[:, :4]
            xyzi.tofile(path)
        elif suffix == '.npy':
            np.save(path, points)
        else:
            np.savez(path, points=points)
    except OSError as err:
        raise UserError(f'cannot write {path}: {err.strerror or err}') from None


# ---- .npy, .npz, .bin -----------------------------------------------------------------------------------------
def _read_array(points, path):
    if points.ndim != 2 or points.shape[1] < 3 or not np.issubdtype(points.dtype, np.number):
        raise UserError(f'{path}: expected an (N, 3+) numeric array, got {points.dtype} {points.shape}')
    return points


def _read_npy(path):
    return _read_array(np.load(path, allow_pickle=False), path)


def _read_npz(path):
    with np.load(path, allow_pickle=False) as archive:
        keys = [k for k in NPZ_KEYS if k in archive.files] or (archive.files if len(archive.files) == 1 else [])
        if not keys:
            raise UserError(f'{path}: expected one array or one named {"/".join(NPZ_KEYS)}, found '
                            f'{", ".join(archive.files) or "none"}')
        return _read_array(archive[keys[0]], path)


def _read_bin(path):
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size % 4:
        raise UserError(f'{path}: size is not a whole number of x,y,z,intensity float32 points')
    return raw.reshape(-1, 4)


_READERS = {'.pcd': _read_pcd, '.ply': _read_ply, '.bin': _read_bin, '.npy': _read_npy, '.npz': _read_npz}


def _one_line(err):
    text = ' '.join(str(err).split()) or type(err).__name__
    return text if len(text) < 200 else text[:197] + '...'


def read_balm_poses(path) -> np.ndarray:
    """BALM's alidarPose.csv: 4 rows a pose, [R | t] then `0,0,0,<timestamp>` -> (K, 4, 4) float64, (K,) stamps."""
    rows = np.loadtxt(path, delimiter=',', usecols=range(4), dtype=np.float64)
    if rows.ndim != 2 or len(rows) % 4:
        raise UserError(f'{path}: expected 4 rows of 4 numbers per pose')
    poses = rows.reshape(-1, 4, 4).copy()
    stamps = poses[:, 3, 3].copy()
    poses[:, 3, :] = [0, 0, 0, 1]
    return poses, stamps

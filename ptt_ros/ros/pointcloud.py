"""sensor_msgs/PointCloud2 <-> numpy, by hand (sensor_msgs_py is not on PyPI).

`from_pointcloud2` reads any field order and offsets, padding inside `point_step` and at the end of rows
(`row_step`), any numeric field type for x/y/z (FLOAT32 and FLOAT64 above all), both byte orders, organised
(height > 1) and unorganised clouds; points with a non-finite coordinate are dropped. A message that cannot be
read raises `MalformedCloud` whose `kind` names the problem, so that a node can count problems per kind.

The reader works on the message's duck type (`fields`, `height`, `width`, `point_step`, `row_step`,
`is_bigendian`, `data`); only `to_pointcloud2` needs `sensor_msgs`.
"""
from dataclasses import dataclass

import numpy as np

# sensor_msgs/PointField datatype constants -> numpy scalar type (byte order added per message).
DATATYPES = {
    1: np.int8, 2: np.uint8, 3: np.int16, 4: np.uint16,
    5: np.int32, 6: np.uint32, 7: np.float32, 8: np.float64,
}
FLOAT32 = 7
INTENSITY_NAMES = ('intensity', 'i', 'reflectivity', 'remission')


class MalformedCloud(ValueError):
    """A PointCloud2 that cannot be read; `kind` is one of KINDS."""

    KINDS = ('missing_field', 'bad_field', 'bad_layout', 'truncated', 'empty')

    def __init__(self, kind, message):
        assert kind in self.KINDS, kind
        super().__init__(message)
        self.kind = kind


@dataclass
class Cloud:
    """Points read from a PointCloud2, after dropping non-finite ones.

    xyz: (N, 3) float32. intensity: (N,) float32, or None when not asked for or absent.
    total: number of points the message declared (width * height), before filtering.
    """
    xyz: np.ndarray
    intensity: object
    total: int

    def stacked(self):
        """(N, 4) float32 [x, y, z, intensity] when intensity is present, else (N, 3)."""
        if self.intensity is None:
            return self.xyz
        return np.concatenate([self.xyz, self.intensity[:, None]], axis=1)


def _field_view(buffer, field, msg, row_step):
    """(height, width) strided view of the first element of `field` inside `buffer` (no copy)."""
    scalar = DATATYPES.get(field.datatype)
    if scalar is None:
        raise MalformedCloud('bad_field', f'field {field.name!r} has unknown datatype {field.datatype}')
    dtype = np.dtype(scalar).newbyteorder('>' if msg.is_bigendian else '<')
    if field.offset < 0 or field.offset + dtype.itemsize > msg.point_step:
        raise MalformedCloud('bad_field', f'field {field.name!r} at offset {field.offset} ({dtype.itemsize} bytes) '
                                          f'does not fit in point_step {msg.point_step}')
    return np.ndarray(shape=(msg.height, msg.width), dtype=dtype, buffer=buffer, offset=field.offset,
                      strides=(row_step, msg.point_step))


def from_pointcloud2(msg, with_intensity=False):
    """Read a PointCloud2 into a `Cloud` (xyz (N, 3) float32, optional intensity (N,) float32).

    Raises MalformedCloud: missing_field (no x, y or z), bad_field (unknown type, field outside point_step),
    bad_layout (point_step 0), truncated (data shorter than the layout needs), empty (width * height == 0).
    """
    by_name = {}
    for field in msg.fields:
        by_name.setdefault(field.name, field)
    missing = [name for name in 'xyz' if name not in by_name]
    if missing:
        present = ', '.join(repr(f.name) for f in msg.fields) or 'none'
        raise MalformedCloud('missing_field', f'no field {"/".join(missing)} (fields: {present})')
    height, width, point_step = int(msg.height), int(msg.width), int(msg.point_step)
    total = height * width
    if total == 0:
        raise MalformedCloud('empty', f'cloud has zero points (width {width}, height {height})')
    if point_step <= 0:
        raise MalformedCloud('bad_layout', f'point_step is {point_step}')
    # Rows may be padded (row_step > width * point_step); a row_step smaller than a row means packed rows.
    row_step = max(int(msg.row_step), width * point_step)
    needed = (height - 1) * row_step + width * point_step
    try:
        buffer = np.frombuffer(msg.data, dtype=np.uint8)
    except TypeError:  # a plain sequence of ints
        buffer = np.asarray(msg.data, dtype=np.uint8)
    if len(buffer) < needed:
        raise MalformedCloud('truncated', f'data has {len(buffer)} bytes, the layout (width {width} x height '
                                          f'{height}, point_step {point_step}, row_step {msg.row_step}) '
                                          f'needs {needed}')
    xyz = np.empty((total, 3), dtype=np.float32)
    for column, name in enumerate('xyz'):
        xyz[:, column] = _field_view(buffer, by_name[name], msg, row_step).reshape(-1)
    finite = np.isfinite(xyz).all(axis=1)
    intensity = None
    if with_intensity:
        name = next((n for n in INTENSITY_NAMES if n in by_name), None)
        if name is not None:
            values = _field_view(buffer, by_name[name], msg, row_step).reshape(-1).astype(np.float32)
            intensity = np.where(np.isfinite(values), values, 0.0).astype(np.float32)
    if not finite.all():
        xyz = xyz[finite]
        intensity = None if intensity is None else intensity[finite]
    return Cloud(xyz=xyz, intensity=intensity, total=total)


def pack(xyz, **fields):
    """Little-endian packed FLOAT32 bytes for points xyz (N, 3) plus named (N,) fields.

    Returns (names, point_step, data bytes); fields appear in the order x, y, z, then keyword order.
    """
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    columns = [xyz] + [np.asarray(v, dtype=np.float32).reshape(-1, 1) for v in fields.values()]
    for name, column in zip(fields, columns[1:]):
        if len(column) != len(xyz):
            raise ValueError(f'field {name!r} has {len(column)} values for {len(xyz)} points')
    block = np.ascontiguousarray(np.concatenate(columns, axis=1), dtype='<f4')
    names = ['x', 'y', 'z', *fields]
    return names, 4 * len(names), block.tobytes()


def to_pointcloud2(xyz, header=None, frame_id=None, stamp=None, **fields):
    """sensor_msgs/PointCloud2 (unorganised, dense, FLOAT32 fields x, y, z, then `fields` in order).

    xyz: (N, 3); fields: name=(N,) arrays (e.g. overlap=scores). header: a std_msgs/Header to copy, or give
    frame_id and stamp (a builtin_interfaces/Time).
    """
    import array

    from sensor_msgs.msg import PointCloud2, PointField

    names, point_step, data = pack(xyz, **fields)
    msg = PointCloud2()
    if header is not None:
        msg.header = header
    if frame_id is not None:
        msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.height = 1
    msg.width = len(data) // point_step
    msg.fields = [PointField(name=name, offset=4 * i, datatype=FLOAT32, count=1) for i, name in enumerate(names)]
    msg.is_bigendian = False
    msg.point_step = point_step
    msg.row_step = point_step * msg.width
    msg.data = array.array('B', data)
    msg.is_dense = True
    return msg

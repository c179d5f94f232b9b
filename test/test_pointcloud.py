"""PointCloud2 <-> numpy: layouts written point by point with `struct` must read back exactly (hypothesis)."""
import array
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import PointCloud2, PointField

from ptt_ros.ros.pointcloud import MalformedCloud, from_pointcloud2, to_pointcloud2

STRUCT_CODES = {PointField.FLOAT32: 'f', PointField.FLOAT64: 'd', PointField.INT16: 'h', PointField.UINT8: 'B',
                PointField.INT32: 'i'}
SIZES = {PointField.FLOAT32: 4, PointField.FLOAT64: 8, PointField.INT16: 2, PointField.UINT8: 1,
         PointField.INT32: 4}


def encode(points, intensity, layout):
    """Write a PointCloud2 with `struct`, one point at a time: an encoder independent of the reader."""
    order, types, gaps, tail, bigendian, height, row_pad = layout
    values = {'x': points[:, 0], 'y': points[:, 1], 'z': points[:, 2], 'intensity': intensity}
    fields, offset = [], 0
    for name, gap in zip(order, gaps):
        offset += gap
        fields.append(PointField(name=name, offset=offset, datatype=types[name], count=1))
        offset += SIZES[types[name]]
    point_step = offset + tail
    width = len(points) // height
    row_step = width * point_step + row_pad
    data = bytearray(row_step * height)
    endian = '>' if bigendian else '<'
    for index in range(width * height):
        row, column = divmod(index, width)
        base = row * row_step + column * point_step
        for field in fields:
            code = STRUCT_CODES[field.datatype]
            value = values[field.name][index]
            struct.pack_into(endian + code, data, base + field.offset, float(value) if code in 'fd' else int(value))
    msg = PointCloud2(height=height, width=width, fields=fields, is_bigendian=bigendian, point_step=point_step,
                      row_step=row_step, is_dense=False)
    msg.data = array.array('B', bytes(data))
    return msg


@st.composite
def layouts(draw):
    order = draw(st.permutations(['x', 'y', 'z', 'intensity']))
    types = {name: draw(st.sampled_from([PointField.FLOAT32, PointField.FLOAT64])) for name in 'xyz'}
    types['intensity'] = draw(st.sampled_from([PointField.FLOAT32, PointField.UINT8, PointField.INT16]))
    gaps = draw(st.lists(st.integers(0, 5), min_size=4, max_size=4))
    tail = draw(st.integers(0, 9))
    return order, types, gaps, tail, draw(st.booleans()), draw(st.sampled_from([1, 2, 4])), draw(st.integers(0, 7))


coordinates = st.one_of(st.floats(-1e4, 1e4, width=32), st.just(float('nan')), st.just(float('inf')),
                        st.just(float('-inf')))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(layout=layouts(), data=st.data())
@pytest.mark.slow
def test_any_layout_reads_back_with_non_finite_points_dropped(layout, data):
    height = layout[5]
    count = height * data.draw(st.integers(1, 12))
    points = np.array(data.draw(st.lists(st.tuples(coordinates, coordinates, coordinates), min_size=count,
                                         max_size=count)), dtype=np.float32).reshape(-1, 3)
    intensity = np.array(data.draw(st.lists(st.integers(0, 120), min_size=count, max_size=count)), np.float32)
    msg = encode(points, intensity, layout)

    cloud = from_pointcloud2(msg, with_intensity=True)

    keep = np.isfinite(points).all(axis=1)
    np.testing.assert_array_equal(cloud.xyz, points[keep])
    np.testing.assert_array_equal(cloud.intensity, intensity[keep])
    assert cloud.xyz.dtype == np.float32 and cloud.xyz.shape == (keep.sum(), 3)
    assert cloud.total == count
    assert cloud.stacked().shape == (keep.sum(), 4)


def test_float64_precision_is_reduced_to_float32_not_truncated():
    points = np.array([[1.0 + 1e-9, -2.5, 1e3 / 3.0]])
    layout = (['z', 'y', 'x', 'intensity'], {'x': 8, 'y': 8, 'z': 8, 'intensity': 7}, [0, 0, 4, 0], 0, True, 1, 0)
    cloud = from_pointcloud2(encode(points, np.zeros(1), layout))
    np.testing.assert_array_equal(cloud.xyz, points.astype(np.float32))
    assert cloud.intensity is None  # not asked for


def test_round_trip_with_extra_field_keeps_order_and_values():
    rng = np.random.default_rng(3)
    xyz = rng.normal(size=(500, 3)).astype(np.float32)
    overlap = rng.uniform(size=500).astype(np.float32)
    msg = to_pointcloud2(xyz, frame_id='velodyne', overlap=overlap)
    assert [f.name for f in msg.fields] == ['x', 'y', 'z', 'overlap']
    assert msg.header.frame_id == 'velodyne' and msg.width == 500 and msg.row_step == 500 * 16
    cloud = from_pointcloud2(msg)
    np.testing.assert_array_equal(cloud.xyz, xyz)
    values = np.frombuffer(bytes(msg.data), dtype='<f4').reshape(-1, 4)[:, 3]
    np.testing.assert_array_equal(values, overlap)


def test_to_pointcloud2_rejects_a_field_of_the_wrong_length():
    with pytest.raises(ValueError, match='overlap'):
        to_pointcloud2(np.zeros((4, 3)), overlap=np.zeros(3))


def _good():
    return to_pointcloud2(np.arange(30, dtype=np.float32).reshape(10, 3), frame_id='f')


@pytest.mark.parametrize('damage, kind, words', [
    (lambda m: setattr(m, 'fields', [f for f in m.fields if f.name != 'y']), 'missing_field', 'no field y'),
    (lambda m: setattr(m, 'fields', []), 'missing_field', 'no field x/y/z'),
    (lambda m: setattr(m, 'data', m.data[:-1]), 'truncated', '119 bytes'),
    (lambda m: setattr(m, 'height', 2), 'truncated', 'needs 240'),
    (lambda m: (setattr(m, 'width', 0), setattr(m, 'data', array.array('B'))), 'empty', 'zero points'),
    (lambda m: setattr(m, 'point_step', 0), 'bad_layout', 'point_step is 0'),
    (lambda m: setattr(m, 'point_step', 8), 'bad_field', "'z' at offset 8"),
    (lambda m: setattr(m.fields[0], 'datatype', 0), 'bad_field', 'unknown datatype'),
])
def test_malformed_clouds_name_their_kind(damage, kind, words):
    msg = _good()
    damage(msg)
    with pytest.raises(MalformedCloud, match=words) as error:
        from_pointcloud2(msg)
    assert error.value.kind == kind


def test_padded_rows_are_skipped():
    """An organised cloud whose rows carry padding bytes (row_step > width * point_step)."""
    xyz = np.arange(24, dtype=np.float32).reshape(8, 3)
    rows = [xyz[:4].astype('<f4').tobytes() + b'\xff' * 5, xyz[4:].astype('<f4').tobytes() + b'\xff' * 5]
    msg = to_pointcloud2(np.zeros((0, 3)))
    msg.height, msg.width, msg.row_step = 2, 4, 4 * 12 + 5
    msg.data = array.array('B', b''.join(rows))
    np.testing.assert_array_equal(from_pointcloud2(msg).xyz, xyz)


@settings(max_examples=300, deadline=None)
@given(height=st.integers(0, 5), width=st.integers(0, 40), point_step=st.integers(0, 40),
       row_step=st.integers(0, 200), bigendian=st.booleans(), data=st.binary(max_size=600),
       fields=st.lists(st.tuples(st.sampled_from(['x', 'y', 'z', 'intensity', 'rgb']), st.integers(0, 48),
                                 st.integers(0, 9)), max_size=6))
def test_random_messages_give_points_or_malformed_cloud(height, width, point_step, row_step, bigendian, data,
                                                        fields):
    msg = PointCloud2(height=height, width=width, point_step=point_step, row_step=row_step,
                      is_bigendian=bigendian,
                      fields=[PointField(name=n, offset=o, datatype=t, count=1) for n, o, t in fields])
    msg.data = array.array('B', data)
    try:
        cloud = from_pointcloud2(msg, with_intensity=True)
    except MalformedCloud as error:
        assert error.kind in MalformedCloud.KINDS
        return
    assert cloud.xyz.ndim == 2 and cloud.xyz.shape[1] == 3 and np.isfinite(cloud.xyz).all()
    assert len(cloud.xyz) <= height * width == cloud.total

"""PCD (ASCII, binary; binary_compressed through Open3D) and PLY (ASCII, binary) files, parsed with numpy: it keeps
the intensity field, names what is wrong with a file in one line, and spares the Open3D import (about a second) on
the command line. data/clouds.py reads and writes every format through these."""
import re

import numpy as np

from ptt_ros.errors import UserError

INTENSITY_NAMES = ('intensity', 'i', 'reflectivity', 'remission')   # as ptt_ros.ros.pointcloud reads them


def _columns(names, data, path):
    """The x, y, z (and intensity where there is one) columns of a table with column `names`."""
    names = list(names)
    missing = [c for c in 'xyz' if c not in names]
    if missing:
        raise UserError(f'{path}: no {", ".join(missing)} field (fields: {" ".join(names) or "none"})')
    keep = [names.index(c) for c in 'xyz'] + [names.index(n) for n in INTENSITY_NAMES if n in names][:1]
    return np.stack([np.asarray(data[k], dtype=np.float32) for k in keep], axis=1)



# ---- PCD ------------------------------------------------------------------------------------------------------
PCD_TYPES = {('F', 4): 'f4', ('F', 8): 'f8', ('I', 1): 'i1', ('I', 2): 'i2', ('I', 4): 'i4', ('I', 8): 'i8',
             ('U', 1): 'u1', ('U', 2): 'u2', ('U', 4): 'u4', ('U', 8): 'u8'}


def _pcd_header(raw):
    """(header dict of upper-case keys -> tokens, DATA encoding, offset of the data) of a PCD file's bytes."""
    header, offset = {}, 0
    while True:
        end = raw.find(b'\n', offset)
        if end < 0:
            raise UserError('no DATA line in the header (not a PCD file?)')
        line = raw[offset:end].decode('ascii', 'replace').strip()
        offset = end + 1
        if not line or line.startswith('#'):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == 'DATA':
            return header, (values or [''])[0].lower(), offset
        if len(header) > 20:
            raise UserError('no DATA line in the header (not a PCD file?)')


def _read_pcd(path):
    raw = path.read_bytes()
    try:
        header, encoding, offset = _pcd_header(raw)
    except UserError as err:
        raise UserError(f'{path}: {err}') from None
    names = header.get('FIELDS', [])
    sizes = [int(s) for s in header.get('SIZE', [])]
    types = [t.upper() for t in header.get('TYPE', [])]
    counts = [int(c) for c in header.get('COUNT', ['1'] * len(names))]
    if not names or not len(names) == len(sizes) == len(types) == len(counts):
        raise UserError(f'{path}: FIELDS, SIZE, TYPE and COUNT disagree in the header')
    width, height = int(header.get('WIDTH', ['0'])[0]), int(header.get('HEIGHT', ['1'])[0])
    n = int(header.get('POINTS', [width * height])[0])
    if encoding == 'binary_compressed':   # LZF: Open3D decodes it, x y z only
        return _read_open3d(path)
    if encoding == 'ascii':
        values = np.array(raw[offset:].split(), dtype=np.float64)
        per_point = sum(counts)
        if values.size < n * per_point:
            raise UserError(f'{path}: {values.size // per_point} of {n} points (truncated?)')
        table = values[:n * per_point].reshape(n, per_point)
        starts = np.cumsum([0] + counts[:-1])
        return _columns(names, [table[:, s] for s in starts], path)
    if encoding != 'binary':
        raise UserError(f'{path}: unknown PCD DATA encoding {encoding!r} (ascii, binary, binary_compressed)')
    try:
        dtype = np.dtype([(f'f{k}', '<' + PCD_TYPES[t, s], (c,) if c > 1 else ())
                          for k, (t, s, c) in enumerate(zip(types, sizes, counts))])
    except KeyError:
        raise UserError(f'{path}: unsupported PCD field type in TYPE {" ".join(types)} SIZE '
                        f'{" ".join(map(str, sizes))}') from None
    if len(raw) - offset < n * dtype.itemsize:
        raise UserError(f'{path}: {(len(raw) - offset) // dtype.itemsize} of {n} points (truncated?)')
    table = np.frombuffer(raw, dtype=dtype, count=n, offset=offset)
    return _columns(names, [table[f'f{k}'] for k in range(len(names))], path)


def _read_open3d(path):
    import open3d as o3d
    cloud = o3d.io.read_point_cloud(str(path))
    points = np.asarray(cloud.points, dtype=np.float32)
    if len(points) == 0:
        raise UserError(f'{path}: no points could be read')
    return points


def _write_pcd(path, points, ascii_data):
    names = ['x', 'y', 'z', 'intensity'][:points.shape[1]]
    header = ('# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n'
              f'FIELDS {" ".join(names)}\nSIZE {" ".join("4" * len(names))}\nTYPE {" ".join("F" * len(names))}\n'
              f'COUNT {" ".join("1" * len(names))}\nWIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n'
              f'POINTS {len(points)}\nDATA {"ascii" if ascii_data else "binary"}\n')
    with open(path, 'wb') as f:
        f.write(header.encode('ascii'))
        if ascii_data:
            np.savetxt(f, points[:, :len(names)], fmt='%.6g')
        else:
            f.write(np.ascontiguousarray(points[:, :len(names)], dtype='<f4').tobytes())


# ---- PLY ------------------------------------------------------------------------------------------------------
PLY_TYPES = {'char': 'i1', 'int8': 'i1', 'uchar': 'u1', 'uint8': 'u1', 'short': 'i2', 'int16': 'i2',
             'ushort': 'u2', 'uint16': 'u2', 'int': 'i4', 'int32': 'i4', 'uint': 'u4', 'uint32': 'u4',
             'float': 'f4', 'float32': 'f4', 'double': 'f8', 'float64': 'f8'}


def _read_ply(path):
    raw = path.read_bytes()
    end = re.search(rb'end_header\r?\n', raw[:65536])
    if not raw.startswith(b'ply') or end is None:
        raise UserError(f'{path}: not a PLY file (no ply ... end_header header)')
    lines = raw[:end.start()].decode('ascii', 'replace').splitlines()
    encoding, elements = None, []      # elements: [name, count, [(property, type)], has a list property]
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ('comment', 'obj_info'):
            continue
        if words[0] == 'format':
            encoding = words[1]
        elif words[0] == 'element':
            elements.append([words[1], int(words[2]), [], False])
        elif words[0] == 'property' and elements:
            if words[1] == 'list':
                elements[-1][3] = True
            elif words[1] in PLY_TYPES:
                elements[-1][2].append((words[2], PLY_TYPES[words[1]]))
            else:
                raise UserError(f'{path}: unknown PLY property type {words[1]!r}')
    names = [e[0] for e in elements]
    if 'vertex' not in names:
        raise UserError(f'{path}: no vertex element')
    before = elements[:names.index('vertex')]
    _, n, properties, has_list = elements[names.index('vertex')]
    if has_list or any(e[3] for e in before):
        raise UserError(f'{path}: PLY lists before or in the vertex element are not supported')
    data = raw[end.end():]
    if encoding == 'ascii':
        rows = data.split(b'\n', sum(e[1] for e in before) + n)
        rows = rows[sum(e[1] for e in before):][:n]
        table = np.array(b' '.join(rows).split(), dtype=np.float64)
        if table.size != n * len(properties):
            raise UserError(f'{path}: {table.size // max(len(properties), 1)} of {n} vertices (truncated?)')
        table = table.reshape(n, len(properties))
        return _columns([p for p, _ in properties], [table[:, k] for k in range(len(properties))], path)
    order = {'binary_little_endian': '<', 'binary_big_endian': '>'}.get(encoding)
    if order is None:
        raise UserError(f'{path}: unknown PLY format {encoding!r}')
    skip = sum(e[1] * np.dtype([(p, order + t) for p, t in e[2]]).itemsize for e in before)
    dtype = np.dtype([(p, order + t) for p, t in properties])
    if len(data) - skip < n * dtype.itemsize:
        raise UserError(f'{path}: {max(len(data) - skip, 0) // dtype.itemsize} of {n} vertices (truncated?)')
    table = np.frombuffer(data, dtype=dtype, count=n, offset=skip)
    return _columns(dtype.names, [table[p] for p in dtype.names], path)


def _write_ply(path, points):
    names = ['x', 'y', 'z', 'intensity'][:points.shape[1]]
    header = ''.join(['ply\nformat binary_little_endian 1.0\n', f'element vertex {len(points)}\n'] +
                     [f'property float {n}\n' for n in names] + ['end_header\n'])
    with open(path, 'wb') as f:
        f.write(header.encode('ascii'))
        f.write(np.ascontiguousarray(points[:, :len(names)], dtype='<f4').tobytes())

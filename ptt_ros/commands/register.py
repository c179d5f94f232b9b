"""`ptt register SOURCE TARGET`: register two point clouds (files or bag messages); print T_target_source, the
success flag, the confidence, the overlap share and the stage times; optionally write them as JSON, the moved
source as a cloud and a picture."""
import json
import re
from pathlib import Path

import numpy as np

from ptt_ros.errors import UserError

# one registration, its outputs closed when run() returns: `ptt` ends the process at once (ptt_ros/cli.py)
EXITS_AT_ONCE = True
# --global, and a map tile without a guess: 4 headings (registrar.config.GLOBAL_HEADINGS) suffice for two scans,
# not for a map (a 178 m hdl64_city tile registered at 8 and 24 headings, not at 4)
SEARCH_HEADINGS = 24


def add_arguments(parser):
    clouds = ('a point cloud file (.pcd ASCII or binary, .ply, KITTI .bin float32 x y z intensity, .npy / .npz '
              '(N, 3+)) or a bag message BAG:TOPIC:INDEX (TOPIC empty: the bag\'s only PointCloud2 topic)')
    parser.add_argument('source', metavar='SOURCE', help='the cloud to move: ' + clouds)
    parser.add_argument('target', metavar='TARGET', help='the cloud to align to (a scan or a map tile): ' + clouds)
    guess = parser.add_mutually_exclusive_group()
    guess.add_argument('--initial', nargs='+', metavar='V',
                       help='a guess of T_target_source: 16 numbers (4x4, row by row), 12 (a KITTI pose line), '
                            '"x y z roll pitch yaw" (m, deg), or a file holding one of these')
    guess.add_argument('--global', dest='global_search', action='store_true',
                       help=f'no guess: search every relative heading ({SEARCH_HEADINGS} network starts)')
    parser.add_argument('--headings', type=int, metavar='N',
                        help='global search at N relative headings (the config\'s search.headings by default)')
    parser.add_argument('--refine', choices=('gicp', 'none'), help="refinement after the network (default: the "
                                                                   "config's, gicp)")
    parser.add_argument('--config', metavar='YAML', help='a RegistrarConfig file (RegistrarConfig.to_yaml writes '
                                                         'one); the flags here override it')
    parser.add_argument('--weights', help="checkpoint (default: the config's, else the shipped one)")
    parser.add_argument('--device', help="auto, cpu, cuda (default: the config's, auto)")
    parser.add_argument('--crop-margin', type=float, default=None, metavar='M',
                        help='a map tile target with a guess is cropped to the source\'s reach plus M metres '
                             'around the guess (default 20)')
    parser.add_argument('--json', metavar='OUT', help='write the result as JSON')
    parser.add_argument('--out', metavar='CLOUD', help='write the source moved into the target frame, in the '
                                                       "source's format (.npy for a bag message)")
    parser.add_argument('--plot', metavar='OUT.png', help='write a top-down and a side view of both clouds, '
                                                          'shaded by overlap')


def run(args):
    from ptt_ros.data.clouds import parse_cloud_source, read_cloud_source
    from ptt_ros.map_target import CROP_MARGIN

    initial = parse_initial(args.initial) if args.initial else None
    if args.global_search and args.headings is not None:
        raise UserError('--global and --headings: give one (--global is --headings '
                        f'{SEARCH_HEADINGS})')
    if args.headings is not None and args.headings < 0:
        raise UserError(f'--headings must be 0 or more, got {args.headings}')
    margin = CROP_MARGIN if args.crop_margin is None else args.crop_margin
    if margin < 0:
        raise UserError(f'--crop-margin must be 0 or more, got {margin:g}')
    out_format = _check_outputs(args, parse_cloud_source(args.source))
    source, source_info = read_cloud_source(args.source)
    target, _ = read_cloud_source(args.target)
    registrar = build_registrar(args)

    from ptt_ros.map_target import frame_target, register_framed
    frame = frame_target(source, target, initial, registrar.config.preprocess.max_range, margin)
    headings = SEARCH_HEADINGS if args.global_search else args.headings
    if frame.mode == 'tile' and (headings is None or headings <= 1):
        headings = SEARCH_HEADINGS   # a tile without a guess: nothing but a global search can find the source
    try:
        result = register_framed(registrar, source, frame, initial, headings)
    except ValueError as err:
        if not str(err).startswith('too few points'):
            raise
        raise UserError(_too_few_points(registrar, source, frame.points, args)) from None
    report = make_report(args, result, frame, headings)
    print(format_report(report))
    _write_outputs(args, report, result, source, target, source_info, out_format)
    return 0


def parse_initial(values) -> np.ndarray:
    """--initial's words -> (4, 4) float64: 16 or 12 numbers, x y z roll pitch yaw (m, deg), or a file of them."""
    from ptt_ros.geometry import pose_from_xyz_rpy
    text = ' '.join(values)
    if len(values) == 1 and Path(values[0]).is_file():
        try:
            text = Path(values[0]).read_text()
        except (OSError, UnicodeDecodeError) as err:
            raise UserError(f'--initial {values[0]}: unreadable ({err})') from None
    try:
        numbers = [float(v) for v in re.split(r'[\s,;\[\]]+', text.strip()) if v]
    except ValueError:
        raise UserError(f'--initial {text.strip()[:60]!r}: expected numbers or a file of numbers') from None
    if not np.all(np.isfinite(numbers)):
        raise UserError('--initial: not every number is finite')
    if len(numbers) == 6:
        x, y, z, roll, pitch, yaw = numbers
        return pose_from_xyz_rpy(x, y, z, *np.radians([roll, pitch, yaw]))
    if len(numbers) not in (12, 16):
        raise UserError(f'--initial: {len(numbers)} numbers; expected 16 (4x4), 12 (3x4) or 6 '
                        '(x y z roll pitch yaw in m and deg)')
    T = np.eye(4)
    T[:len(numbers) // 4] = np.reshape(numbers, (-1, 4))
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        raise UserError(f'--initial: the last row is {T[3].tolist()}, not 0 0 0 1')
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
        raise UserError('--initial: the 3x3 part is not a rotation (not orthonormal, or a reflection)')
    return T


def build_registrar(args):
    """The Registrar of --config with --weights, --device and --refine on top. Prior first is off unless --config
    turns it on: its calibration judges odometry priors, and with a guess onto a map tile it accepted GICP's pose
    3.4 m off (the network's hypotheses and the 'gicp' calibration reject it)."""
    import yaml
    from ptt_ros.registrar.config import RegistrarConfig
    from ptt_ros.registrar.registrar import Registrar
    config = RegistrarConfig.from_yaml(args.config) if args.config else None
    options = dict(weights=args.weights, device=args.device, refine=args.refine)
    named = args.config and 'prior_first' in ((yaml.safe_load(Path(args.config).read_text()) or {}).get('search') or {})
    if not named:
        options['search.prior_first'] = False
    return Registrar.from_config(config, **{k: v for k, v in options.items() if v is not None})


def make_report(args, result, frame, headings) -> dict:
    """The result as a JSON-ready dict."""
    from ptt_ros.geometry import xyz_rpy
    x, y, z, *angles = xyz_rpy(result.transform)
    roll, pitch, yaw = np.degrees(angles)
    overlap = result.evidence.get('overlap_share')
    return dict(
        source=args.source, target=args.target,
        T_target_source=np.asarray(result.transform, dtype=np.float64).tolist(),
        translation_m=dict(x=x, y=y, z=z), rotation_deg=dict(roll=roll, pitch=pitch, yaw=yaw),
        success=bool(result.success), reason=result.reason, confidence=float(result.confidence),
        overlap_share=None if overlap is None else float(overlap), hypothesis=result.hypothesis,
        degenerate=bool(result.degenerate), scale=float(result.scale), headings=headings, target_mode=frame.mode,
        target_note=frame.describe(), timings_ms={k: float(v) for k, v in result.timings_ms.items()})


def format_report(report) -> str:
    rows = ['T_target_source:'] + ['  ' + ' '.join(f'{v:12.6f}' for v in row) for row in report['T_target_source']]
    t, r = report['translation_m'], report['rotation_deg']
    rows.append(f"x y z: {t['x']:.3f} {t['y']:.3f} {t['z']:.3f} m   roll pitch yaw: {r['roll']:.3f} "
                f"{r['pitch']:.3f} {r['yaw']:.3f} deg")
    rows.append(f"success: {str(report['success']).lower()} ({_verdict(report)})")
    rows.append(f"confidence: {report['confidence']:.3f}")
    share = report['overlap_share']
    rows.append('overlap share: ' + ('n/a' if share is None else f'{share:.3f}'))
    if report['scale'] != 1.0:   # registrar/scale.py: the lengths of a scene smaller than a street
        rows.append(f"scale: {report['scale']:g} (grids, radii and bounds at this multiple of a street scan's)")
    if report['target_note']:
        rows.append(report['target_note'])
    rows.append('timings (ms): ' + ', '.join(f'{k} {v:.1f}' for k, v in report['timings_ms'].items()))
    return '\n'.join(rows)


def _verdict(report) -> str:
    return 'accepted' if report['success'] else f"rejected: {report['reason']}"


def _check_outputs(args, source_info):
    """Fails before any work on an output that cannot be written; returns the --out cloud format."""
    for option in ('json', 'out', 'plot'):
        value = getattr(args, option)
        if value is not None and not Path(value).parent.is_dir():
            raise UserError(f'--{option} {value}: the folder {Path(value).parent} does not exist')
    if args.plot is not None and Path(args.plot).suffix.lower() != '.png':
        raise UserError(f'--plot {args.plot}: write a .png')
    if args.out is None:
        return None
    wanted = '.npy' if source_info.format == 'bag' else source_info.format
    suffix = Path(args.out).suffix.lower()
    if suffix != wanted:
        what = 'a bag message' if source_info.format == 'bag' else f'a {wanted} file'
        raise UserError(f'--out {args.out}: the source is {what}, so the moved source is written as {wanted}; '
                        f'give a {wanted} path')
    return wanted


def _write_outputs(args, report, result, source, target, source_info, out_format):
    from ptt_ros.geometry import transform_points
    if args.json:
        _write_text(args.json, json.dumps(report, indent=2) + '\n', '--json')
    if args.out:
        from ptt_ros.data.clouds import write_cloud
        moved = np.array(source, dtype=np.float32)
        moved[:, :3] = transform_points(source, result.transform)
        write_cloud(args.out, moved, like=source_info.path if out_format == '.pcd' else None)
    if args.plot:
        write_plot(args.plot, report, result, source, target)


def write_plot(path, report, result, source, target):
    """The picture of --plot: the first-stage points of both clouds shaded by their overlap scores (the clouds
    as given where the result holds no first-stage points)."""
    from ptt_ros.evaluation.plots import plot_registration
    from ptt_ros.geometry import transform_points
    t, r = report['translation_m'], report['rotation_deg']
    title = (f"{Path(report['source']).name} -> {Path(report['target']).name}\n"
             f"x {t['x']:.2f}  y {t['y']:.2f}  z {t['z']:.2f} m,  roll {r['roll']:.2f}  pitch {r['pitch']:.2f}  "
             f"yaw {r['yaw']:.2f} deg\nconfidence {report['confidence']:.2f}, {_verdict(report)}")
    first_source, first_target = result.points_source is not None, result.points_target is not None
    moved = transform_points(result.points_source if first_source else source, result.transform)
    try:
        plot_registration(path, np.asarray(result.points_target if first_target else target)[:, :3],
                          result.overlap_target if first_target else None, moved,
                          result.overlap_source if first_source else None, result.transform[:3, 3], title)
    except OSError as err:
        raise UserError(f'--plot {path}: cannot write ({err.strerror or err})') from None


def _write_text(path, text, option):
    try:
        Path(path).write_text(text)
    except OSError as err:
        raise UserError(f'{option} {path}: cannot write ({err.strerror or err})') from None


def _too_few_points(registrar, source, target, args) -> str:
    """Which cloud the Registrar found too small, in one line."""
    from ptt_ros.registrar.registrar import MIN_POINTS
    pre = registrar.config.preprocess
    counts = {name: len(registrar.preprocess(points)) for name, points in (('source', source), ('target', target))}
    name = min(counts, key=counts.get)
    return (f'{name} {getattr(args, name)}: {counts[name]} points after preprocessing (voxel {pre.voxel_size:g} m, '
            f'range {pre.min_range:g}-{pre.max_range:g} m), the Registrar needs at least {MIN_POINTS}')

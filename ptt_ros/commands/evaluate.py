"""`ptt eval INPUT --method ... --out DIR`: score registration methods on a bag or KITTI folder against ground truth."""
import json

from ptt_ros.evaluation.methods import METHODS

DEFAULT_METHODS = 'ptt+gicp,ptt-odometry,kiss-icp'   # pair registration, the node's odometry, the baseline


def add_arguments(parser):
    parser.add_argument('input', metavar='INPUT',
                        help='rosbag2 bag (MCAP or sqlite3 folder), ROS 1 .bag, or KITTI-layout folder')
    parser.add_argument('--method', default=DEFAULT_METHODS,
                        help=f'comma-separated, from {", ".join(METHODS)} (default %(default)s)')
    parser.add_argument('--pairs', default='consecutive',
                        help='consecutive | K (every K-th frame) | e.g. 10m (next frame >= 10 m away); '
                             'default %(default)s')
    parser.add_argument('--topic', help='PointCloud2 topic (default: the bag\'s only one)')
    gt = parser.add_mutually_exclusive_group()
    gt.add_argument('--gt-topic', help='ground-truth pose topic in the bag (default /ground_truth)')
    gt.add_argument('--gt-poses', metavar='FILE',
                    help='ground truth as a KITTI (one pose a scan) or TUM (stamped) file, LiDAR frame')
    parser.add_argument('--gt-calib', metavar='CALIB',
                        help='KITTI calib.txt: --gt-poses are cam0-frame poses, converted with its Tr')
    parser.add_argument('--rre-max', type=float, default=5.0, help='success: RRE below this (deg, default 5)')
    parser.add_argument('--rte-max', type=float, default=2.0, help='success: RTE below this (m, default 2)')
    parser.add_argument('--config', metavar='YAML',
                        help='PTT: a RegistrarConfig file (sections preprocess, network, search, refine, scoring, '
                             'landmarks, gates; see RegistrarConfig.to_yaml); the flags below override it')
    parser.add_argument('--weights', help='PTT checkpoint (default: the config\'s, else the shipped one)')
    parser.add_argument('--device', help='PTT device: auto, cpu, cuda (default: the config\'s, auto)')
    parser.add_argument('--negatives', type=int, default=0, metavar='N',
                        help='also register N pairs of evaluated scans more than 100 m apart (they share nothing) '
                             'and report how many each method rejects')
    parser.add_argument('--out', required=True, metavar='DIR', help='output folder')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')


def evaluate(args, methods=None):
    """Run the evaluation described by parsed `args`; returns (metrics dict, output folder)."""
    from ptt_ros.errors import UserError
    from ptt_ros.evaluation.methods import DESCRIPTIONS, make_method, parse_methods
    from ptt_ros.evaluation.negatives import run_negatives
    from ptt_ros.evaluation.pairs import parse_pairs
    from ptt_ros.evaluation.pairwise import Thresholds
    from ptt_ros.evaluation.report import check_output_dir, staged_output_dir, write_outputs
    from ptt_ros.evaluation.runner import run_methods, score
    from ptt_ros.evaluation.sources import open_source

    out = check_output_dir(args.out)
    names = parse_methods(args.method)
    spec = parse_pairs(args.pairs)
    if args.rre_max <= 0 or args.rte_max <= 0:
        raise UserError('--rre-max and --rte-max must be positive')
    if args.gt_calib and not args.gt_poses:
        raise UserError('--gt-calib needs --gt-poses')
    thresholds = Thresholds(args.rre_max, args.rte_max)
    config = None
    if getattr(args, 'config', None):
        from ptt_ros.registrar.config import RegistrarConfig
        config = RegistrarConfig.from_yaml(args.config)
    negatives = getattr(args, 'negatives', 0) or 0
    if negatives < 0:
        raise UserError('--negatives must be 0 or more')
    source = open_source(args.input, args.topic, args.gt_topic, args.gt_poses, args.gt_calib)
    try:
        methods = methods if methods is not None else [
            make_method(n, weights=args.weights, device=args.device, config=config)
            for n in names]
        evaluation = run_methods(source, names, spec, progress=not args.quiet, methods=methods)
        rejected = run_negatives(source, evaluation, methods, negatives, progress=not args.quiet) if negatives \
            else {}
    finally:
        source.close()
    scores = score(evaluation, thresholds)
    for name, (pairs, count) in rejected.items():
        scores.methods[name].update(negatives=pairs, negatives_rejected=count)
    info = {'input': source.description, 'pairs': spec.text, 'pairs_description': spec.describe(),
            'thresholds': {'rre_max_deg': thresholds.rre_max_deg, 'rte_max_m': thresholds.rte_max_m}}
    with staged_output_dir(out) as staging:
        write_outputs(staging, info, evaluation, scores, {n: DESCRIPTIONS[n] for n in evaluation.runs})
    return json.loads((out / 'metrics.json').read_text()), out


def run(args):
    from ptt_ros.evaluation.report import format_table
    metrics, out = evaluate(args)
    print(format_table(metrics['methods']))
    for note in metrics['notes']:
        print('note:', note)
    print(f'report: {out / "report.md"}  plots: {out / "trajectories.png"}, {out / "errors.png"}  '
          f'metrics: {out / "metrics.json"}')
    return 0

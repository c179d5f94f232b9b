"""`ptt label INPUT --out DIR`: pseudo ground truth for a recording without any (KISS-ICP, GICP-checked pairs)."""
from ptt_ros.data.label import LabelConfig

DEFAULTS = LabelConfig()
# flag help, one per LabelConfig field; the defaults come from LabelConfig
HELP = {
    'max_range': 'KISS-ICP range crop in m; its voxel is max_range / 100',
    'max_distance': 'pairs up to this distance between the chained positions, m',
    'pairs_per_scan': 'partners of each scan, spread over the distances (the next scan always among them)',
    'gicp_resolution': 'GICP grid, m',
    'gicp_max_distance': 'GICP correspondence distance, m',
    'threads': 'GICP threads',
    'max_chain_deg': 'drop a pair whose refined pose differs from the chained one by more, deg',
    'max_chain_m': 'the same in m, plus --max-chain-drift times the pair\'s distance',
    'max_chain_drift': 'share of the pair\'s distance added to --max-chain-m (chained drift grows with distance)',
    'max_fwd_bwd_deg': 'drop a pair whose forward GICP differs from the inverse backward one by more, deg',
    'max_fwd_bwd_m': 'the same in m',
    'min_inlier_ratio': 'drop a pair that aligns a smaller share of the source (the worse direction)',
}


def add_arguments(parser):
    parser.add_argument('input', metavar='INPUT',
                        help='KITTI-layout folder (velodyne/*.bin), rosbag2 bag (MCAP or sqlite3) or ROS 1 .bag')
    parser.add_argument('--out', required=True, metavar='DIR',
                        help='output KITTI-layout folder: velodyne/, poses.txt, times.txt, pairs.csv, label.json')
    parser.add_argument('--topic', help='PointCloud2 topic (default: the bag\'s only one)')
    for name, text in HELP.items():
        default = getattr(DEFAULTS, name)
        parser.add_argument('--' + name.replace('_', '-'), type=type(default), default=default,
                            help=f'{text} (default %(default)s)')
    parser.add_argument('--force', action='store_true', help='overwrite an existing output folder')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')


def run(args):
    from ptt_ros.data.label import config_fields, label
    config = LabelConfig(**{name: getattr(args, name) for name in config_fields()})
    summary = label(args.input, args.out, config, topic=args.topic, force=args.force, progress=not args.quiet)
    dropped = ', '.join(f'{reason} {count}' for reason, count in summary['dropped'].items())
    print(f'{args.out}: {summary["scans"]} scans, {summary["path_length_m"]:.1f} m; {summary["pairs_kept"]} of '
          f'{summary["pairs_checked"]} pairs kept (failed checks: {dropped}); {summary["seconds"]["total"]:.1f} s')
    return 0

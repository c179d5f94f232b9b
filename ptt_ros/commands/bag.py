"""`ptt bag from-kitti DIR --out BAG` converts a KITTI folder to rosbag2; `ptt bag info BAG` lists its topics."""


def add_arguments(parser):
    sub = parser.add_subparsers(dest='bag_command', metavar='ACTION', required=True)
    convert = sub.add_parser('from-kitti', help='a KITTI odometry folder (real or simulated) to a rosbag2 bag',
                             description='Write a KITTI-layout folder (velodyne/*.bin, poses.txt, calib.txt, '
                                         'times.txt) as a rosbag2 bag: PointCloud2 scans and nav_msgs/Odometry '
                                         'ground truth in the LiDAR frame.')
    convert.add_argument('kitti_dir', metavar='DIR', help='KITTI-layout sequence folder')
    convert.add_argument('--out', required=True, metavar='BAG', help='bag folder to create')
    convert.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    convert.add_argument('--topic', default='/velodyne_points', help='PointCloud2 topic (default %(default)s)')
    convert.add_argument('--frame', default='velodyne', help='frame_id of the scans (default %(default)s)')
    convert.add_argument('--gt-topic', default='/ground_truth', help='Odometry topic (default %(default)s)')
    convert.add_argument('--world-frame', default='world', help='frame_id of the ground truth (default %(default)s)')
    convert.add_argument('--overwrite', action='store_true', help='replace BAG when it exists')
    convert.add_argument('--quiet', action='store_true', help='no progress bar')
    info = sub.add_parser('info', help='topics, types, message counts and duration of a bag')
    info.add_argument('bag', metavar='BAG', help='rosbag2 folder (MCAP or sqlite3) or ROS 1 .bag file')


def run(args):
    if args.bag_command == 'from-kitti':
        from ptt_ros.bag.from_kitti import kitti_to_bag
        summary = kitti_to_bag(args.kitti_dir, args.out, storage=args.storage, topic=args.topic, frame=args.frame,
                               gt_topic=args.gt_topic, world_frame=args.world_frame, overwrite=args.overwrite,
                               progress=not args.quiet)
        gt = f', {summary.ground_truth} ground-truth poses on {args.gt_topic}' if summary.ground_truth else \
            ' (no poses.txt: no ground truth)'
        print(f'wrote {summary.path} ({args.storage}): {summary.scans} scans on {args.topic}{gt}, '
              f'{summary.duration_s:.1f} s')
        return 0
    from ptt_ros.bag.reader import BagReader
    with BagReader(args.bag) as bag:
        print(f'{bag.path}: {sum(i.count for i in bag.topics.values())} messages, {bag.duration_ns / 1e9:.3f} s')
        width = max((len(t) for t in bag.topics), default=0)
        for topic, info in sorted(bag.topics.items()):
            print(f'  {topic:<{width}}  {info.count:>7}  {info.msgtype}')
    return 0

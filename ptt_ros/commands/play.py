"""`ptt play BAG [--rate R] [--loop]`: publish a bag over DDS with its recorded timing (no `ros2 bag` needed)."""


def add_arguments(parser):
    parser.add_argument('bag', metavar='BAG', help='rosbag2 folder (MCAP or sqlite3) or ROS 1 .bag file')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default %(default)s)')
    parser.add_argument('--loop', action='store_true', help='start again at the end, until Ctrl-C')
    parser.add_argument('--reliable', action='store_true',
                        help='publish PointCloud2 with reliable QoS (default: best effort, like a LiDAR driver)')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics (default: all)')
    parser.add_argument('--delay', type=float, default=1.0,
                        help='seconds to wait after creating the publishers, for discovery (default %(default)s)')
    parser.add_argument('--wait-subscribers', type=int, default=0, metavar='N',
                        help='before playing, wait until each PointCloud2 topic has N subscribers (default 0)')


def run(args):
    from ptt_ros.bag.player import play
    count = play(args.bag, rate=args.rate, loop=args.loop, reliable=args.reliable, delay_s=args.delay,
                 topics=args.topics, wait_subscribers=args.wait_subscribers)
    print(f'published {count} messages')
    return 0

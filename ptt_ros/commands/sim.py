"""`ptt sim`: simulate a LiDAR drive and write it in the KITTI odometry layout."""
from ptt_ros.errors import UserError


def add_arguments(parser):
    from ptt_ros.data.sim.route import STYLE_NAMES
    from ptt_ros.data.sim.sensors import SENSORS
    from ptt_ros.data.sim.simulator import SCENES
    parser.add_argument('--sensor', default='hdl64', help=f'sensor model: {", ".join(SENSORS)} (default hdl64)')
    parser.add_argument('--frames', type=int, default=200, help='number of scans at 10 Hz (default 200)')
    parser.add_argument('--seed', type=int, default=7, help='scene, route and noise seed (default 7)')
    parser.add_argument('--out', required=True, help='output folder (velodyne/, poses.txt, calib.txt, times.txt)')
    parser.add_argument('--scene', default='street',
                        help=f'{", ".join(SCENES)}: a street drive, or a walk indoors (default street)')
    parser.add_argument('--styles', default=None,
                        help=f'comma-separated street styles to draw from: {",".join(STYLE_NAMES)} (default all)')
    parser.add_argument('--distortion', action='store_true', help='motion distortion within each sweep (raw scans)')
    parser.add_argument('--threads', type=int, default=2, help='ray-casting threads (default 2)')
    parser.add_argument('--force', action='store_true', help='overwrite a non-empty output folder')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')


def run(args):
    from tqdm import tqdm

    from ptt_ros.data.sim import simulate_sequence
    if args.frames < 1:
        raise UserError(f'--frames must be at least 1, got {args.frames}')
    if args.threads < 1:
        raise UserError(f'--threads must be at least 1, got {args.threads}')
    styles = [s.strip() for s in args.styles.split(',') if s.strip()] if args.styles else None

    def progress(frames):
        return tqdm(frames, desc=f'sim {args.sensor} seed {args.seed}', unit='scan', disable=args.quiet)
    out = simulate_sequence(args.out, sensor=args.sensor, frames=args.frames, seed=args.seed, force=args.force,
                            progress=progress, styles=styles, distortion=args.distortion, threads=args.threads,
                            scene=args.scene)
    if not args.quiet:
        print(f'wrote {args.frames} scans to {out}')
    return 0

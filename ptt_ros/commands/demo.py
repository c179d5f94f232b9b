"""`ptt demo`: simulate a short HDL-64E drive, record it as MCAP, evaluate ptt+gicp and ptt-odometry against kiss-icp,
print the table.

Needs no network and no data. Without shipped weights (or without the Registrar) it evaluates gicp against
kiss-icp instead and says so.
"""
import argparse
import time
from pathlib import Path

from ptt_ros.commands.evaluate import DEFAULT_METHODS

DEFAULT_OUT = 'demo_out'
FALLBACK_METHODS = 'gicp,kiss-icp'


def add_arguments(parser):
    parser.add_argument('--out', default=DEFAULT_OUT, help='output folder (default %(default)s/)')
    parser.add_argument('--frames', type=int, default=40, help='scans to simulate at 10 Hz (default %(default)s)')
    parser.add_argument('--seed', type=int, default=1, help='simulation seed (default %(default)s)')
    parser.add_argument('--sensor', default='hdl64', help='simulated sensor (default %(default)s)')
    parser.add_argument('--method', default=DEFAULT_METHODS, help='methods to compare (default %(default)s)')
    parser.add_argument('--weights', help='PTT checkpoint (default: the shipped one)')
    parser.add_argument('--device', help='PTT device: auto, cpu, cuda (default auto)')
    parser.add_argument('--quiet', action='store_true', help='no progress bars')


def ptt_unavailable(weights):
    """Why the PTT methods cannot run here (a one-line reason), or None when they can."""
    try:
        import ptt_ros.registrar.registrar  # noqa: F401
    except ImportError as err:
        return f'the Registrar cannot be imported ({err})'
    from ptt_ros.weights import default_weights_path
    path = Path(weights) if weights else default_weights_path()
    return None if path.is_file() else f'no weights file {path}'


def run(args):
    from ptt_ros.bag.from_kitti import sequence_to_bag
    from ptt_ros.commands import evaluate
    from ptt_ros.data.sim.simulator import Simulator
    from ptt_ros.errors import UserError
    from ptt_ros.evaluation.report import check_output_dir, format_table

    out = check_output_dir(args.out)
    if args.frames < 2:
        raise UserError(f'--frames must be at least 2, got {args.frames}')
    methods = args.method
    if any(m.strip().startswith('ptt') for m in methods.split(',')):
        reason = ptt_unavailable(args.weights)
        if reason:
            print(f'ptt demo: {reason}; evaluating {FALLBACK_METHODS} instead of {methods}')
            methods = FALLBACK_METHODS
    start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    print(f'simulating {args.frames} {args.sensor} scans (seed {args.seed}) into {out / "drive"} (MCAP)')
    sim = Simulator(seed=args.seed, sensor=args.sensor, frames=args.frames)
    sequence_to_bag(sim, out / 'drive', poses=sim.poses, storage='mcap', overwrite=True, progress=not args.quiet)
    print(f'evaluating {methods} on {out / "drive"}')
    eval_args = argparse.Namespace(input=str(out / 'drive'), method=methods, pairs='consecutive', topic=None,
                                   gt_topic=None, gt_poses=None, gt_calib=None, rre_max=5.0, rte_max=2.0,
                                   weights=args.weights, device=args.device, out=str(out / 'eval'),
                                   quiet=args.quiet)
    metrics, eval_dir = evaluate.evaluate(eval_args)
    print()
    print(format_table(metrics['methods']))
    for note in metrics['notes']:
        print('note:', note)
    print(f'\nreport:  {eval_dir / "report.md"}\nplots:   {eval_dir / "trajectories.png"}, '
          f'{eval_dir / "errors.png"}\nmetrics: {eval_dir / "metrics.json"}\nbag:     {out / "drive"} '
          f'(replay it: ptt play {out / "drive"})\ntook {time.perf_counter() - start:.0f} s')
    return 0

"""The `ptt` command: one subcommand a module in ptt_ros/commands/, imported only when used.

Each command module defines `add_arguments(parser)` and `run(args) -> int`; its one-line help lives here so that
`ptt --help` imports nothing heavy.
"""
import argparse
import atexit
import gc
import importlib
import os
import sys

from ptt_ros.errors import UserError

# name -> (module under ptt_ros.commands, one-line help)
COMMANDS = {
    'sim': ('sim', 'simulate a LiDAR drive and write it in the KITTI odometry layout'),
    'bag': ('bag', 'convert recordings to rosbag2 (from-kitti) and inspect bags'),
    'eval': ('evaluate', 'replay a bag or KITTI folder, score methods against ground truth, write a report'),
    'label': ('label', 'pseudo ground truth for a recording without any: KISS-ICP odometry, GICP-refined and checked pairs'),
    'register': ('register', 'register two point clouds (files or bag messages): the transform, its confidence, a picture'),
    'play': ('play', 'publish a bag over DDS with its original timing'),
    'train': ('train', 'train the Point Tree Transformer from a YAML config'),
    'average': ('average', 'average several weights exports of one run into one weights file'),
    'demo': ('demo', 'simulate a short drive, evaluate ptt+gicp against kiss-icp, print the table'),
}


def _load(name):
    return importlib.import_module('ptt_ros.commands.' + COMMANDS[name][0])


def build_parser(selected=None):
    parser = argparse.ArgumentParser(prog='ptt', description='Point Tree Transformer registration tools.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name in COMMANDS:
        help_text = COMMANDS[name][1]
        if name != selected:
            sub.add_parser(name, help=help_text)
            continue
        module = _load(name)
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(sub_parser)
        sub_parser.set_defaults(_module=module)
    return parser


def main(argv=None):
    ends_process = argv is None
    if ends_process:
        # the process ends after main: the interpreter's last garbage collections over torch's objects would
        # only add about 0.5 s to every command
        atexit.register(gc.freeze)
    argv = sys.argv[1:] if argv is None else argv
    selected = next((a for a in argv if not a.startswith('-')), None)
    if selected not in COMMANDS:
        selected = None
    parser = build_parser(selected)
    args = parser.parse_args(argv)
    if getattr(args, '_module', None) is None:
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        code = int(args._module.run(args) or 0)
    except UserError as err:
        print(f'ptt {args.command}: error: {err}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'ptt {args.command}: interrupted', file=sys.stderr)
        return 130
    if ends_process and getattr(args._module, 'EXITS_AT_ONCE', False):
        # its outputs are written and closed: the interpreter's teardown of torch's modules would add half a second
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (BrokenPipeError, OSError):   # a reader that stopped early (`| head`): nothing left to say
                pass
        os._exit(code)
    return code


if __name__ == '__main__':
    sys.exit(main())

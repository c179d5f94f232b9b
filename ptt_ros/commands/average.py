"""`ptt average`: the mean of several weights exports of one run (stochastic weight averaging)."""
from pathlib import Path

from ptt_ros.errors import UserError


def add_arguments(parser):
    parser.add_argument('inputs', nargs='+', help='weights files (.pt with their .json cards) of one model config')
    parser.add_argument('--out', required=True, help='the averaged weights file to write (.pt; its .json card too)')
    parser.add_argument('--force', action='store_true', help='overwrite an existing output file')


def run(args):
    from ptt_ros.weights import average_weights, save_weights
    out = Path(args.out)
    if out.suffix != '.pt':
        raise UserError(f'--out must end in .pt, got {out}')
    if out.exists() and not args.force:
        raise UserError(f'{out} exists (use --force to overwrite)')
    if any(out.resolve() == Path(p).resolve() for p in args.inputs):
        raise UserError(f'{out} is one of the inputs')
    model = average_weights(args.inputs)
    card = save_weights(model, out, dict(averaged_from=[str(p) for p in args.inputs]))
    print(f'{out}: mean of {len(args.inputs)} files, sha256 {card["sha256"]}')
    return 0

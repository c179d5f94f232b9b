"""`ptt train --config config/train.yaml` (the recipe, every stage in order, resumable) or one stage's
`--config config/train_<name>.yaml [--resume]`."""
from ptt_ros.errors import UserError
from ptt_ros.training.config import load_train_config
from ptt_ros.training.recipe import is_recipe, load_recipe, run_recipe


def add_arguments(parser):
    parser.add_argument('--config', required=True,
                        help='training YAML: config/train.yaml (the recipe of the shipped weights; it resumes by '
                             'itself) or one stage, e.g. config/train_cpu.yaml')
    parser.add_argument('--resume', action='store_true', help='continue from <out_dir>/checkpoint.pt')
    parser.add_argument('--max-steps', type=int, default=None, help='stop after this many more steps')
    parser.add_argument('--max-minutes', type=float, default=None, help='stop (with a checkpoint) after this long')
    parser.add_argument('--device', default=None, help='override the config: cpu, cuda, auto')
    parser.add_argument('--out-dir', default=None, help='override the config output folder')


def run(args):
    from ptt_ros.training.trainer import Trainer
    if is_recipe(args.config):
        if args.out_dir or args.max_steps:
            raise UserError('--out-dir and --max-steps are for one stage; the recipe names its own (use '
                            '--max-minutes to stop it early)')
        return 0 if run_recipe(load_recipe(args.config), args.device, args.max_minutes) else 3
    cfg = load_train_config(args.config)
    if args.device:
        cfg.device = args.device
    if args.out_dir:
        cfg.out_dir = args.out_dir
    trainer = Trainer(cfg, resume=args.resume)
    step = trainer.run(max_steps=args.max_steps, max_minutes=args.max_minutes)
    if trainer.rank == 0:
        print(f'stopped at step {step}; checkpoint {trainer.checkpoint_path}')
    return 0

"""Training: exact resume, DDP with gloo on 2 CPU processes, config errors, weights round trip."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from conftest import shared_data
from ptt_ros.errors import UserError
from ptt_ros.training.config import load_train_config
from ptt_ros.training.trainer import Trainer
from ptt_ros.weights import load_weights, save_weights

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out

TINY_MODEL = {'d_model': 32, 'num_heads': 2, 'num_layers': 1, 'max_points': 3000,
              'backbone': {'first_voxel': 1.0, 'num_stages': 3, 'widths': [16, 32, 32], 'max_neighbors': 12}}


def write_config(tmp_path, name='tiny', **extra):
    kitti = str(shared_data('kitti07_first4'))
    cfg = dict(name=name, out_dir=str(tmp_path / name), model=TINY_MODEL, steps=100, workers=0, threads=1,
               log_every=1, val_every=0, checkpoint_minutes=100,
               data=dict(train=[{'kitti': kitti}], val=[{'kitti': kitti}], max_offset=3, val_offset=2, val_pairs=2))
    cfg.update(extra)
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_resume_is_exact(tmp_path):
    straight = Trainer(load_train_config(write_config(tmp_path, 'straight')))
    straight.run(max_steps=4)
    first = Trainer(load_train_config(write_config(tmp_path, 'split')))
    first.run(max_steps=2)
    second = Trainer(load_train_config(write_config(tmp_path, 'split')), resume=True)
    assert second.step == 2
    second.run(max_steps=2)
    assert second.step == 4
    for (name, a), b in zip(straight.model.state_dict().items(), second.model.state_dict().values()):
        assert torch.equal(a, b), name
    rows = (tmp_path / 'split' / 'log.csv').read_text().strip().splitlines()
    assert rows[0].startswith('step,') and len(rows) == 5


def test_validation_reports_registration_metrics(tmp_path):
    trainer = Trainer(load_train_config(write_config(tmp_path)))
    metrics = trainer.validate()
    assert {'odom_RR', 'global_RR', 'odom_RTE_all_median'} <= set(metrics)
    assert 0.0 <= metrics['odom_RR'] <= 1.0


def test_validation_reports_the_local_hypothesis_beside_the_network(tmp_path):
    """With lambda_local the validation also scores the local hypothesis; the network's own figures stay those of
    the same weights without it."""
    plain = Trainer(load_train_config(write_config(tmp_path, 'plain'))).validate()
    model = dict(TINY_MODEL, lambda_local=1.0, local_stages=[2])
    metrics = Trainer(load_train_config(write_config(tmp_path, 'local', model=model))).validate()
    assert 0.0 <= metrics['val_local_odom_RR'] <= 1.0
    assert (metrics['val_local_global_RR'] is None) == (metrics['global_RR'] is None)   # this folder: one pair
    assert not any(k.startswith('train_local') for k in metrics)   # no labelled training source here
    assert {k: v for k, v in metrics.items() if 'local' not in k} == plain


def test_keep_exports_keeps_every_validation_export(tmp_path):
    trainer = Trainer(load_train_config(write_config(tmp_path, 'keep', val_every=1, keep_exports=True)))
    trainer.run(max_steps=2)
    exports = sorted(p.name for p in (tmp_path / 'keep' / 'exports').glob('*.pt'))
    assert exports == ['step1.pt', 'step2.pt']
    assert load_weights(tmp_path / 'keep' / 'exports' / 'step2.pt') is not None
    plain = Trainer(load_train_config(write_config(tmp_path, 'plain', val_every=1)))
    plain.run(max_steps=1)
    assert (tmp_path / 'plain' / 'last.pt').is_file() and not (tmp_path / 'plain' / 'exports').exists()


def test_ddp_gloo_two_processes(tmp_path):
    path = write_config(tmp_path, 'ddp')
    torchrun = Path(sys.executable).parent / 'torchrun'
    env = dict(os.environ, OMP_NUM_THREADS='1', MASTER_ADDR='127.0.0.1')
    result = subprocess.run([str(torchrun), '--standalone', '--nproc_per_node', '2', '-m', 'ptt_ros.cli', 'train',
                             '--config', str(path), '--max-steps', '2'],
                            capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    state = torch.load(tmp_path / 'ddp' / 'checkpoint.pt', weights_only=True)
    assert state['step'] == 2
    assert all(torch.isfinite(v).all() for v in state['model'].values())


def test_config_errors_are_one_line(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('steps: 3\nbogus_key: 1\ndata: {train: [{kitti: /nonexistent}]}\n')
    with pytest.raises(UserError, match='unknown keys'):
        load_train_config(bad)
    result = subprocess.run([sys.executable, '-m', 'ptt_ros.cli', 'train', '--config', str(tmp_path / 'none.yaml')],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert 'does not exist' in result.stderr and 'Traceback' not in result.stderr


def test_weights_round_trip_and_integrity(tmp_path):
    trainer = Trainer(load_train_config(write_config(tmp_path)))
    path = tmp_path / 'w.pt'
    save_weights(trainer.model, path)
    loaded = load_weights(path)
    for a, b in zip(trainer.model.state_dict().values(), loaded.state_dict().values()):
        assert torch.equal(a, b)
    data = bytearray(path.read_bytes())
    data[-20] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(UserError, match='sha256'):
        load_weights(path)
    # a pickle that is not a state dict is refused, even with a matching card
    evil = tmp_path / 'evil.pt'
    torch.save({'a': [1, 2, 3]}, evil)
    card = (tmp_path / 'w.json').read_text().replace(
        __import__('json').loads((tmp_path / 'w.json').read_text())['sha256'],
        __import__('ptt_ros.weights', fromlist=['sha256_of']).sha256_of(evil))
    (tmp_path / 'evil.json').write_text(card)
    with pytest.raises(UserError, match='not a state dict'):
        load_weights(evil)


def test_init_weights_copies_matching_tensors(tmp_path):
    source = Trainer(load_train_config(write_config(tmp_path, 'coords')))
    save_weights(source.model, tmp_path / 'coords.pt')
    model = dict(TINY_MODEL, decoder='matching')
    warm = Trainer(load_train_config(write_config(tmp_path, 'warm', model=model,
                                                  init_weights=str(tmp_path / 'coords.pt'))))
    src_state, warm_state = source.model.state_dict(), warm.model.state_dict()
    shared = [k for k in warm_state if k.startswith(('backbone', 'encoder', 'decoder.overlap'))]
    assert len(shared) > 20 and all(torch.equal(warm_state[k], src_state[k]) for k in shared)
    assert 'decoder.query.weight' in warm_state and 'decoder.corr.0.weight' not in warm_state
    with pytest.raises(UserError, match='init_weights: no such file'):
        Trainer(load_train_config(write_config(tmp_path, 'missing', init_weights=str(tmp_path / 'nope.pt'))))


def test_hold_term_starts_at_zero_from_its_teacher_and_needs_one(tmp_path):
    """Warm-started from its teacher the student's hold term is zero at the first step and logged; the hold needs
    the local features and a teacher file."""
    model = dict(TINY_MODEL, lambda_local=1.0, local_stages=[1, 2])
    teacher = Trainer(load_train_config(write_config(tmp_path, 'teacher', model=model)))
    save_weights(teacher.model, tmp_path / 'teacher.pt')
    held = Trainer(load_train_config(write_config(tmp_path, 'held', model=model, lambda_hold=5.0,
                                                  init_weights=str(tmp_path / 'teacher.pt'),
                                                  hold_weights=str(tmp_path / 'teacher.pt'))))
    held.run(max_steps=3)
    rows = [line.split(',') for line in (tmp_path / 'held' / 'log.csv').read_text().strip().splitlines()]
    hold = [float(r[rows[0].index('hold')]) for r in rows[1:]]
    assert hold[0] < 1e-5 and hold[-1] > hold[0]
    with pytest.raises(UserError, match='needs hold_weights'):
        Trainer(load_train_config(write_config(tmp_path, 'no_teacher', model=model, lambda_hold=1.0)))
    with pytest.raises(UserError, match='lambda_local'):
        Trainer(load_train_config(write_config(tmp_path, 'no_local', lambda_hold=1.0,
                                               hold_weights=str(tmp_path / 'teacher.pt'))))


def test_average_of_exports_is_their_mean_and_cli_errors_are_one_line(tmp_path):
    a = Trainer(load_train_config(write_config(tmp_path, 'a'))).model
    b = Trainer(load_train_config(write_config(tmp_path, 'b', seed=1))).model
    with torch.no_grad():
        for p in b.parameters():
            p.add_(torch.randn_like(p))
    save_weights(a, tmp_path / 'a.pt')
    save_weights(b, tmp_path / 'b.pt')
    out = tmp_path / 'mean.pt'
    cli = [sys.executable, '-m', 'ptt_ros.cli', 'average']
    result = subprocess.run(cli + [str(tmp_path / 'a.pt'), str(tmp_path / 'b.pt'), '--out', str(out)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    mean = load_weights(out)   # its card carries the sha256 of what was written
    sa, sb = a.state_dict(), b.state_dict()
    for key, value in mean.state_dict().items():
        assert torch.allclose(value, (sa[key] + sb[key]) / 2, atol=1e-6)
    assert not torch.allclose(mean.state_dict()['decoder.overlap.weight'], sa['decoder.overlap.weight'])
    # a fine-tune's changed loss weights do not stop averaging
    tuned = Trainer(load_train_config(write_config(tmp_path, 't', model=dict(TINY_MODEL, lambda_match=0.5)))).model
    save_weights(tuned, tmp_path / 't.pt')
    result = subprocess.run(cli + [str(tmp_path / 'a.pt'), str(tmp_path / 't.pt'), '--out', str(tmp_path / 'at.pt')],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    # a different config, an existing output, a single input: a one-line reason each, no traceback
    other = Trainer(load_train_config(write_config(tmp_path, 'c', model=dict(TINY_MODEL, d_model=16)))).model
    save_weights(other, tmp_path / 'c.pt')
    for args, reason in (([tmp_path / 'a.pt', tmp_path / 'c.pt', '--out', tmp_path / 'x.pt'], 'different model'),
                         ([tmp_path / 'a.pt', tmp_path / 'b.pt', '--out', out], 'exists'),
                         ([tmp_path / 'a.pt', '--out', tmp_path / 'y.pt'], 'at least two')):
        result = subprocess.run(cli + [str(x) for x in args], capture_output=True, text=True)
        assert result.returncode == 2 and reason in result.stderr and 'Traceback' not in result.stderr


def test_prealigned_pairs_are_the_ground_truth_up_to_a_small_error():
    """prealign_prob 1: every non-global source arrives moved into the target's frame up to the small error
    (translation <= prealign_m, yaw <= prealign_deg), and T still maps it onto the target."""
    import numpy as np
    from scipy.spatial.transform import Rotation
    from ptt_ros.geometry import transform_points
    from ptt_ros.model.config import PTTConfig
    from ptt_ros.training.config import DataConfig
    from ptt_ros.training.data import TrainPairs, resolve_sources
    sequences = resolve_sources([{'kitti': str(shared_data('kitti07_first4'))}], 'unused')
    plain = DataConfig(max_offset=3, global_prob=0.0, dropout=0.0, jitter_m=0.0, pair_yaw_deg=0.0)
    aligned = DataConfig(max_offset=3, global_prob=0.0, dropout=0.0, jitter_m=0.0, pair_yaw_deg=0.0, prealign_prob=1.0,
                         prealign_m=0.8, prealign_deg=2.0)
    for k in range(4):
        src0, _, T0, info0 = TrainPairs(sequences, plain, PTTConfig.cpu(), seed=0).sample(k)
        src, tgt, T, info = TrainPairs(sequences, aligned, PTTConfig.cpu(), seed=0).sample(k)
        assert (info['i'], info['j']) == (info0['i'], info0['j'])
        assert np.linalg.norm(T[:3, 3]) <= 0.8 + 1e-6
        assert np.degrees(np.linalg.norm(Rotation.from_matrix(T[:3, :3]).as_rotvec())) <= 2.0 + 0.6
        # both samples put the same raw points at the same place in the target frame
        np.testing.assert_allclose(transform_points(src[:, :3], T), transform_points(src0[:, :3], T0), atol=1e-3)


def labelled_copy(tmp_path, pairs):
    """kitti07_first4 copied with a pairs.csv of `pairs` [(i, j)] whose T is the folder's own relative pose."""
    import shutil
    from ptt_ros.data.kitti import KittiSequence
    from ptt_ros.data.labelled_pairs import LabelledPair, write_pairs
    folder = tmp_path / 'labelled'
    shutil.copytree(shared_data('kitti07_first4'), folder)
    seq = KittiSequence(folder)
    quality = dict(inlier_ratio=0.9, chain_rre_deg=0.0, chain_rte_m=0.0, fwd_bwd_rre_deg=0.0, fwd_bwd_rte_m=0.0)
    write_pairs(folder / 'pairs.csv', [LabelledPair(i, j, seq.relative_pose(i, j), 12.0, quality) for i, j in pairs])
    return folder


def test_labelled_sources_give_their_pairs_within_their_scans_and_weights_mix_sources(tmp_path):
    import numpy as np
    import pytest
    from ptt_ros.errors import UserError
    from ptt_ros.model.config import PTTConfig
    from ptt_ros.training.config import DataConfig
    from ptt_ros.training.data import TrainPairs, resolve_sources, source_weights, validation_pairs
    folder = labelled_copy(tmp_path, [(0, 3), (0, 1), (2, 3)])
    plain = DataConfig(max_offset=3, global_prob=0.0, dropout=0.0, jitter_m=0.0, small_yaw_deg=0.0, pair_yaw_deg=0.0)
    sources = resolve_sources([{'kitti': str(folder), 'scans': [0, 2]}], 'unused')
    assert [(p.i, p.j) for p in sources[0].pairs] == [(0, 1)]          # (0, 3) and (2, 3) leave the scans
    seen = set()
    for k in range(12):
        src, tgt, T, info = TrainPairs(sources, plain, PTTConfig.cpu(), seed=0, augment=False).sample(k)
        seen.add((info['i'], info['j']))
        np.testing.assert_allclose(T, sources[0].sequence.relative_pose(info['i'], info['j']), atol=1e-3)
    assert seen == {(0, 1), (1, 0)}                                     # either way round
    # an explicit weight shares the sampling between sources; without any, length decides
    mixed = resolve_sources([{'kitti': str(folder), 'weight': 3.0},
                             {'kitti': str(shared_data('kitti07_first4'))}], 'unused')
    np.testing.assert_allclose(source_weights(mixed, 1), [0.75, 0.25])
    assert mixed[1].pairs is None
    np.testing.assert_allclose(source_weights(resolve_sources([{'kitti': str(folder)}] * 2, 'unused'), 1), [0.5, 0.5])
    # validation takes a labelled source's pairs at least 10 m apart
    val = validation_pairs(resolve_sources([{'kitti': str(folder)}], 'unused'), DataConfig(val_pairs=10))
    assert len(val) == 3
    with pytest.raises(UserError, match='weight must be positive'):
        resolve_sources([{'kitti': str(folder), 'weight': 0}], 'unused')
    with pytest.raises(UserError, match='outside'):
        resolve_sources([{'kitti': str(folder), 'scans': [0, 9]}], 'unused')


def test_attention_training_leaves_the_backbone_as_it_was_and_validates_the_attention(tmp_path):
    model = dict(TINY_MODEL, positional='geometric', lambda_attention=1.0, decoder='matching')
    trainer = Trainer(load_train_config(write_config(tmp_path, 'attention', model=model, train_only='attention')))
    before = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    trainer.run(max_steps=3)
    after = trainer.model.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith(('encoder.', 'decoder.', 'feat_proj')) for k in changed)
    assert any(k.startswith('encoder.') for k in changed)
    rows = (tmp_path / 'attention' / 'log.csv').read_text().strip().splitlines()
    header = rows[0].split(',')
    assert 'attention' in header and rows[-1].split(',')[header.index('attention')] != ''
    metrics = trainer.validate()
    assert 0.0 <= metrics['val_attention_local_odom_RR'] <= 1.0
    assert 0.0 <= metrics['val_attention_inlier_ratio'] <= 1.0
    assert 0.0 <= metrics['val_overlap_auc'] <= 1.0   # how the decoder's overlap scores rank the true overlap


def test_joint_training_trains_the_backbone_and_validates_both_hypotheses(tmp_path):
    """The attention and the backbone trained together: the local and the attention hypotheses both validated."""
    model = dict(TINY_MODEL, positional='geometric', lambda_attention=1.0, lambda_local=1.0, local_stages=[2],
                 decoder='matching')
    trainer = Trainer(load_train_config(write_config(tmp_path, 'joint', model=model)))
    before = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    trainer.run(max_steps=2)
    changed = {k for k, v in trainer.model.state_dict().items() if not torch.equal(before[k], v)}
    assert any(k.startswith('backbone.') for k in changed) and any(k.startswith('encoder.') for k in changed)
    metrics = trainer.validate()
    assert 0.0 <= metrics['val_local_odom_RR'] <= 1.0
    assert 0.0 <= metrics['val_attention_local_odom_RR'] <= 1.0
    assert 0.0 <= metrics['val_attention_inlier_ratio'] <= 1.0


def test_the_recipe_runs_its_stages_in_order_and_resumes_where_it_stopped(tmp_path, capsys):
    from ptt_ros.training.recipe import load_recipe, run_recipe
    first = write_config(tmp_path, 'first', steps=2)
    second = write_config(tmp_path, 'second', steps=2, val_every=1)
    recipe_path = tmp_path / 'recipe.yaml'
    recipe_path.write_text(yaml.safe_dump(dict(out_dir=str(tmp_path / 'recipe'), stages=[
        dict(name='a', config=str(first), steps=2),
        dict(name='b', config=str(second), steps=2, init='a', average=[1, 2])])))
    recipe = load_recipe(recipe_path)
    assert not run_recipe(recipe, max_minutes=1e-6)     # stopped after a step of the first stage
    assert not (tmp_path / 'recipe' / 'a.pt').exists()
    capsys.readouterr()
    assert run_recipe(recipe)
    assert 'stage a: ' + str(first) + ' from step 1 to 2' in capsys.readouterr().out   # resumed, not restarted
    a, b = load_weights(tmp_path / 'recipe' / 'a.pt'), load_weights(tmp_path / 'recipe' / 'b.pt')
    exports = [load_weights(tmp_path / 'recipe' / 'b' / 'exports' / f'step{s}.pt') for s in (1, 2)]
    name = 'feat_proj'
    assert torch.allclose(b.state_dict()[name], (exports[0].state_dict()[name] + exports[1].state_dict()[name]) / 2)
    assert not torch.equal(a.state_dict()[name], b.state_dict()[name])
    assert run_recipe(recipe)                           # done: every stage is skipped
    assert capsys.readouterr().out.count('done (') == 2
    # one export named: the stage's weights are that export, not the last step's model
    recipe_path.write_text(yaml.safe_dump(dict(out_dir=str(tmp_path / 'one'), stages=[
        dict(name='c', config=str(second), steps=2, average=[1])])))
    assert run_recipe(load_recipe(recipe_path))
    one = load_weights(tmp_path / 'one' / 'c.pt').state_dict()
    export = load_weights(tmp_path / 'one' / 'c' / 'exports' / 'step1.pt').state_dict()
    assert all(torch.equal(one[k], export[k]) for k in one)


def test_a_recipe_refuses_a_stage_it_cannot_run(tmp_path):
    from ptt_ros.training.recipe import load_recipe
    stage = write_config(tmp_path, 'stage', steps=2, val_every=2)
    for stages, message in (([dict(name='a', config=str(stage), steps=2, init='missing')], 'neither'),
                            ([dict(name='a', config=str(stage), steps=4, average=[3])], 'not an export'),
                            ([], 'no stages')):
        path = tmp_path / 'recipe.yaml'
        path.write_text(yaml.safe_dump(dict(stages=stages)))
        with pytest.raises(UserError, match=message):
            load_recipe(path)


def test_a_stop_signal_to_the_whole_process_group_ends_with_a_checkpoint_and_no_traceback(tmp_path):
    """`pkill -f 'ptt train'` or Ctrl-C signals the trainer and its data-loader worker at once."""
    import signal
    import time
    config = write_config(tmp_path, 'stopped', steps=100000, workers=1)
    ptt = Path(sys.executable).with_name('ptt')
    proc = subprocess.Popen([str(ptt), 'train', '--config', str(config)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    log = tmp_path / 'stopped' / 'log.csv'
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not log.is_file() or len(log.read_text().splitlines()) < 3):
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert 'Traceback' not in err and 'killed by signal' not in err, err
    assert 'stopped at step' in out
    step = torch.load(tmp_path / 'stopped' / 'checkpoint.pt', weights_only=True)['step']
    assert step >= 2


def test_a_pair_at_scale_is_shown_in_the_units_the_registrar_registers_it_in(tmp_path):
    import numpy as np
    from ptt_ros import Registrar
    from ptt_ros.data.kitti import KittiSequence
    from ptt_ros.data.sim import Simulator
    from ptt_ros.training.data import registered_units
    registrar = Registrar.from_pretrained()
    sim = Simulator(seed=8000, sensor='os0-128', frames=3, scene='office')
    src, tgt, T = sim.scan(1), sim.scan(0), sim.relative_pose(0, 1)
    scale = min(registrar.prepare(src).scale, registrar.prepare(tgt).scale)
    assert scale < 1.0
    shown_src, shown_tgt, shown_T = registered_units(src, tgt, T)
    np.testing.assert_allclose(shown_src[:, :3] * scale, src[:, :3], rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(shown_tgt[:, :3] * scale, tgt[:, :3], rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(shown_T[:3, 3] * scale, T[:3, 3], atol=1e-9)
    np.testing.assert_array_equal(shown_T[:3, :3], T[:3, :3])
    street = KittiSequence(shared_data('kitti07_first4'))
    a, b = street.scan(1), street.scan(0)
    assert registered_units(a, b, np.eye(4))[0] is a    # a street pair is at scale 1: as it is
    # through a training config's source: the sampled pair is the drive's, in those units
    from ptt_ros.training.config import DataConfig
    from ptt_ros.training.data import TrainPairs, resolve_sources
    spec = {'sim': {'sensor': 'os0-128', 'scene': 'office', 'seeds': [8000], 'frames': 3}, 'at_scale': True}
    sources = resolve_sources([spec], tmp_path)
    pair_src, pair_tgt, pair_T, info = TrainPairs(sources, DataConfig(max_offset=1), None, seed=0,
                                                  augment=False).sample(0)
    drive = sources[0].sequence
    raw_src, raw_tgt = drive.scan(info['j']), drive.scan(info['i'])
    expected = registered_units(raw_src, raw_tgt, drive.relative_pose(info['i'], info['j']))
    np.testing.assert_allclose(pair_src, expected[0])
    np.testing.assert_allclose(pair_T, expected[2])
    assert np.abs(pair_tgt[:, :3]).max() > np.abs(raw_tgt[:, :3]).max() * 1.3   # shown larger than it is

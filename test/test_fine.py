"""The fine matcher below the superpoints (model/fine.py): rigid corrections, training it alone, the Registrar."""
import numpy as np
import pytest
import torch
import yaml

from conftest import shared_data
from ptt_ros import Registrar
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.errors import UserError
from ptt_ros.model import PointTreeTransformer, PTTConfig, prepare_first_stage, prepare_scan
from ptt_ros.model.fine import FineMatcher
from ptt_ros.training.config import load_train_config
from ptt_ros.training.data import moved, random_motion
from ptt_ros.training.trainer import Trainer

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out

TINY = dict(d_model=32, num_heads=2, num_layers=1, max_points=3000, decoder='matching', fine=True, fine_dim=16,
            fine_iterations=2)
TINY_BACKBONE = dict(first_voxel=1.0, num_stages=3, widths=[16, 32, 32], max_neighbors=12)


def tiny_model(**extra):
    d = dict(TINY, **extra)
    d['backbone'] = dict(TINY_BACKBONE)
    return PointTreeTransformer(PTTConfig.from_dict(d)).eval()


@pytest.fixture(scope='module')
def kitti_pair():
    seq = KittiSequence(shared_data('kitti07_first4'))
    return seq.scan(1), seq.scan(0), seq.relative_pose(0, 1)


def test_the_correction_is_rigid_and_its_loss_trains_only_the_fine_matcher(kitti_pair):
    src, tgt, T = kitti_pair
    model = tiny_model()
    M = random_motion(np.random.default_rng(3), 2.0, 0.5, 1.0) @ T        # nearly aligned, as after the passes
    a, b = prepare_scan(moved(M, src), model.cfg), prepare_scan(tgt, model.cfg)
    with torch.no_grad():
        (_, fa), (_, fb) = model.embed_with_first(a), model.embed_with_first(b)
        C = model.fine_transform(a.first_stage, b.first_stage, fa, fb).double()
        # the first stage alone gives the same inputs, and features computed inside the same correction
        alone = prepare_first_stage(moved(M, src), model.cfg)
        assert torch.equal(alone.points, a.first_points) and torch.equal(alone.conv_nbr, a.pyramid.conv_nbr[0])
        assert torch.allclose(model.fine_transform(alone, b.first_stage).double(), C, atol=1e-5)
    R = C[:3, :3]
    assert torch.allclose(R @ R.t(), torch.eye(3, dtype=R.dtype), atol=1e-5)
    assert abs(float(torch.linalg.det(R)) - 1) < 1e-5
    assert float(C[:3, 3].norm()) < 3 * model.cfg.fine_search_radius   # correspondences lie within the radius
    model.train()
    truth = torch.from_numpy(T @ np.linalg.inv(M)).float()
    parts = model.fine_loss(a, b, truth)
    assert torch.isfinite(parts['loss']) and float(parts['fine_corr'].detach()) > 0
    parts['loss'].backward()
    with_grad = {n for n, p in model.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0}
    assert with_grad and all(n.startswith('fine.') for n in with_grad)


def test_points_with_no_target_nearby_have_no_correspondence():
    fine = FineMatcher(in_dim=4, kernel_points=15, dim=8, neighbors=4, radius=1.0)
    ys = torch.rand(50, 3) * 5
    xs = torch.cat([ys[:10] + 0.05, torch.full((5, 3), 100.0)])
    from pykdtree.kdtree import KDTree
    corr, conf, valid = fine.match(xs, torch.randn(15, 8), ys, torch.randn(50, 8), KDTree(ys.numpy()))
    assert valid[:10].all() and not valid[10:].any()
    assert torch.isfinite(corr).all() and torch.isfinite(conf).all()
    # a correspondence is a weighted mean of target points within the radius
    assert ((corr[:10] - xs[:10]).norm(dim=1) < 1.0).all()


def test_train_only_fine_keeps_every_coarse_tensor_and_validates_the_correction(tmp_path):
    kitti = str(shared_data('kitti07_first4'))
    model = dict(TINY, backbone=TINY_BACKBONE)
    cfg = dict(name='fine', out_dir=str(tmp_path / 'fine'), model=model, steps=4, workers=0, threads=1, log_every=1,
               val_every=4, checkpoint_minutes=100, train_only='fine', lr=1e-3,
               data=dict(train=[{'kitti': kitti}], val=[{'kitti': kitti}], max_offset=2, val_offset=2, val_pairs=2,
                         global_prob=0.0, prealign_prob=1.0, pair_yaw_deg=0.0))
    path = tmp_path / 'fine.yaml'
    path.write_text(yaml.safe_dump(cfg))
    trainer = Trainer(load_train_config(path))
    before = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    trainer.run()
    after = trainer.model.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith('fine.') for k in changed)
    line = (tmp_path / 'fine' / 'val.log').read_text()
    assert 'fine_before_RTE_mean=' in line and 'fine_after_RTE_mean=' in line
    header = (tmp_path / 'fine' / 'log.csv').read_text().splitlines()[0]
    assert 'fine_pose' in header


def test_train_only_fine_without_a_fine_matcher_is_a_clear_error(tmp_path):
    path = tmp_path / 'bad.yaml'
    data = dict(train=[{'kitti': str(shared_data('kitti07_first4'))}])
    path.write_text(yaml.safe_dump(dict(out_dir=str(tmp_path / 'bad'), train_only='fine', data=data)))
    with pytest.raises(UserError, match='fine matcher'):
        Trainer(load_train_config(path))
    path.write_text(yaml.safe_dump(dict(out_dir=str(tmp_path / 'bad'), train_only='encoder', data=data)))
    with pytest.raises(UserError, match='train_only'):
        Trainer(load_train_config(path))


def test_the_registrar_runs_the_fine_matcher_only_without_gicp(kitti_pair):
    src, tgt, _ = kitti_pair
    model = tiny_model()
    assert Registrar(model, refine='gicp').fine_iterations == 0
    registrar = Registrar(model, refine='none')
    assert registrar.fine_iterations == model.cfg.fine_iterations
    assert registrar.local_stages == (2,)   # local.stages (2, 3): this network has no stage 3
    with pytest.raises(UserError, match='local.stages'):
        Registrar(model, **{'local.stages': (5,)})
    for headings in (0, 2):   # one pass, and the heading search
        result = registrar.register(src, tgt, headings=headings)
        assert 'fine' in result.timings_ms
        assert result.timings_ms['total'] >= result.timings_ms['fine']
    coarse = tiny_model(fine=False)
    with pytest.raises(UserError, match='fine matcher'):
        Registrar(coarse, refine='none', fine_iterations=2)
    assert Registrar(coarse, refine='none').fine_iterations == 0

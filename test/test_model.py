"""The Point Tree Transformer: PTA vs full attention, tree invariants, Procrustes, the full network."""
import numpy as np
import pytest
import torch

from ptt_ros.errors import UserError
from ptt_ros.model import PointTreeTransformer, PTTConfig
from ptt_ros.model import attention
from ptt_ros.model.attention import PointTreeAttention
from ptt_ros.model.device import resolve_device
from ptt_ros.model.procrustes import apply_transform, weighted_procrustes
from ptt_ros.model.tree import build_tree


def random_cloud(n, seed, extent=40.0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-extent, extent, (n, 3)).astype(np.float32)
    pts[:, 2] *= 0.1
    return pts


def random_features(tree, d):
    """Per tree layer (N_l, d) float64 standard normal features."""
    return [torch.randn(len(c), d, dtype=torch.float64) for c in tree.coords]


def random_rigid(seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = rng.uniform(-5, 5, 3)
    return torch.tensor(T, dtype=torch.float64)


# ---- tree -------------------------------------------------------------------------------------------------
def test_tree_invariants():
    pts = random_cloud(500, 0)
    tree = build_tree(pts, voxel=6.0, layers=3, group_factor=2)
    assert tree.num_layers == 3
    assert torch.equal(tree.coords[-1], torch.from_numpy(pts)[tree.order])
    assert sorted(tree.order.tolist()) == list(range(500))
    for l in range(1, 3):
        parent = tree.parent[l]
        n_c = len(tree.coords[l - 1])
        assert parent.shape == (len(tree.coords[l]),)           # exactly one parent each
        assert int(parent.min()) >= 0 and int(parent.max()) < n_c
        assert torch.unique(parent).numel() == n_c              # no childless coarse node
        # coarse coordinates are the means of their children
        for i in range(n_c):
            kids = tree.coords[l][parent == i]
            assert torch.allclose(tree.coords[l - 1][i], kids.mean(0), atol=1e-4)
        # children and parent indices agree, both ways
        children = tree.children[l - 1][:-1]
        n_d = len(tree.coords[l])
        for i in range(n_c):
            kids = children[i][children[i] < n_d]
            assert torch.equal(kids, torch.nonzero(parent == i).flatten())
        assert (tree.children[l - 1][-1] == n_d).all()          # the padding row
    assert len(tree.coords[0]) < len(tree.coords[1]) < len(tree.coords[2])


def test_pyramid_on_threads_is_the_same_pyramid():
    from ptt_ros.model.config import BackboneConfig
    from ptt_ros.model.pyramid import build_pyramid, grid_subsample
    cfg = BackboneConfig()
    pts, _ = grid_subsample(random_cloud(4000, 8), cfg.first_voxel)
    one, two = build_pyramid(pts, cfg, threads=1), build_pyramid(pts, cfg, threads=2)
    assert len(one.points) == cfg.num_stages and one.pool_w[0] is None
    for name in ('points', 'conv_nbr', 'conv_w', 'pool_nbr', 'pool_w', 'cell'):
        for a, b in zip(getattr(one, name), getattr(two, name)):
            assert (a is None and b is None) or torch.equal(a, b), name
    # pooling weights look up the denser stage, convolution weights their own
    assert one.pool_nbr[1].max() <= len(one.points[0]) and one.conv_nbr[1].max() <= len(one.points[1])


# ---- attention --------------------------------------------------------------------------------------------
@pytest.mark.parametrize('same', [True, False])
def test_pta_equals_full_attention_when_s_covers_all_keys(same):
    torch.manual_seed(0)
    d = 32
    tx = build_tree(random_cloud(300, 1), 8.0, 3)
    ty = tx if same else build_tree(random_cloud(260, 2), 8.0, 3)
    fx = random_features(tx, d)
    fy = fx if same else random_features(ty, d)
    s = max(len(c) for c in tx.coords + ty.coords)
    pta = PointTreeAttention(d, 4, top_s=s, mode='pta').double()
    full = PointTreeAttention(d, 4, top_s=s, mode='full').double()
    full.load_state_dict(pta.state_dict())
    px, py = pta(tx, fx, ty, fy, cross=not same)
    qx, qy = full(tx, fx, ty, fy, cross=not same)
    assert torch.allclose(px, qx, atol=1e-5)
    assert torch.allclose(py, qy, atol=1e-5)
    # with a small S the attention really is restricted, so the result differs
    sparse = PointTreeAttention(d, 4, top_s=2, mode='pta').double()
    sparse.load_state_dict(pta.state_dict())
    assert not torch.allclose(sparse(tx, fx, ty, fy, cross=not same)[0], qx, atol=1e-3)


def test_densest_pta_layer_is_plain_attention_of_guided_features():
    """With S covering everything, the densest output equals MA(Psi_X, Psi_Y) computed by hand."""
    torch.manual_seed(1)
    d = 16
    tx, ty = build_tree(random_cloud(120, 3), 8.0, 2), build_tree(random_cloud(100, 4), 8.0, 2)
    fx = random_features(tx, d)
    fy = random_features(ty, d)
    pta = PointTreeAttention(d, 2, top_s=1000).double()
    out_x, _ = pta(tx, fx, ty, fy)
    mha = pta.mha
    phi_x0 = mha.full(fx[0], fy[0])[0]
    phi_y0 = mha.full(fy[0], fx[0])[0]
    psi_x = fx[1] + phi_x0[tx.parent[1]]
    psi_y = fy[1] + phi_y0[ty.parent[1]]
    q = mha.split(mha.q(psi_x)).transpose(0, 1)
    k = mha.split(mha.k(psi_y)).transpose(0, 1)
    v = mha.split(mha.v(psi_y)).transpose(0, 1)
    attn = torch.softmax(q @ k.transpose(1, 2) / np.sqrt(mha.dh), -1)
    expected = mha.out((attn @ v).transpose(0, 1).flatten(1))
    assert torch.allclose(out_x, expected, atol=1e-8)


@pytest.mark.parametrize('cross', [True, False])
def test_dense_masked_layers_equal_the_grouped_ones(cross, monkeypatch):
    """Small layers attend through one masked product (attention.DENSE_LIMIT): the same key sets, the same
    outputs as the grouped gathers, with S small enough to restrict the attention."""
    torch.manual_seed(2)
    d = 32
    tx, ty = build_tree(random_cloud(300, 5), 8.0, 3), build_tree(random_cloud(240, 6), 8.0, 3)
    fx = random_features(tx, d)
    fy = random_features(ty, d)
    pta = PointTreeAttention(d, 4, top_s=3).double()
    monkeypatch.setattr(attention, 'DENSE_LIMIT', 0)
    grouped = pta(tx, fx, ty, fy, cross=cross)
    monkeypatch.setattr(attention, 'DENSE_LIMIT', 1 << 30)
    dense = pta(tx, fx, ty, fy, cross=cross)
    for a, b in zip(grouped, dense):
        assert torch.allclose(a, b, atol=1e-10)
    # only the middle layer dense, the densest grouped: the hand-over between the layouts
    monkeypatch.setattr(attention, 'DENSE_LIMIT', len(tx.coords[1]) * len(ty.coords[1]))
    for a, b in zip(grouped, pta(tx, fx, ty, fy, cross=cross)):
        assert torch.allclose(a, b, atol=1e-10)


# ---- Procrustes -------------------------------------------------------------------------------------------
def test_procrustes_recovers_transform_and_ignores_zero_weight_outliers():
    for seed in range(5):
        T = random_rigid(seed)
        src = torch.tensor(random_cloud(200, seed + 10), dtype=torch.float64)
        dst = apply_transform(T, src)
        assert torch.allclose(weighted_procrustes(src, dst, torch.ones(200, dtype=torch.float64)), T, atol=1e-9)
        w = torch.ones(200, dtype=torch.float64)
        outliers = torch.from_numpy(np.random.default_rng(seed).choice(200, 60, replace=False))
        dst_bad = dst.clone()
        dst_bad[outliers] += torch.randn(60, 3, dtype=torch.float64) * 20
        w[outliers] = 0
        assert torch.allclose(weighted_procrustes(src, dst_bad, w), T, atol=1e-9)
        # with the outliers weighted in, the estimate is off: the weights really matter
        assert not torch.allclose(weighted_procrustes(src, dst_bad, torch.ones_like(w)), T, atol=1e-2)


def test_procrustes_never_returns_a_reflection():
    src = torch.tensor(random_cloud(100, 7), dtype=torch.float64)
    mirrored = src * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)
    R = weighted_procrustes(src, mirrored, torch.ones(100, dtype=torch.float64))[:3, :3]
    assert torch.det(R) == pytest.approx(1.0, abs=1e-9)
    assert torch.allclose(R @ R.t(), torch.eye(3, dtype=torch.float64), atol=1e-9)


# ---- the whole network ------------------------------------------------------------------------------------
def scan_pair(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    ground = np.c_[rng.uniform(-40, 40, (n // 2, 2)), rng.normal(-1.7, 0.03, n // 2)]
    walls = np.c_[rng.uniform(-40, 40, n // 2), rng.choice([-8.0, 9.0], n // 2), rng.uniform(-1.7, 4, n // 2)]
    walls[::3, [0, 1]] = walls[::3, [1, 0]]
    src = np.r_[ground, walls].astype(np.float32)
    yaw = 0.2
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:3, 3] = [1.5, -0.5, 0.0]
    tgt = (src @ T[:3, :3].T + T[:3, 3]).astype(np.float32) + rng.normal(0, 0.02, src.shape).astype(np.float32)
    return src, tgt, torch.tensor(T)


@pytest.mark.slow
def test_forward_backward_on_20k_point_scans():
    torch.manual_seed(0)
    model = PointTreeTransformer(PTTConfig.cpu())
    assert model.parameter_count() > 100_000
    src, tgt, T = scan_pair()
    a, b = model.prepare(src), model.prepare(tgt)
    out = model(a, b)
    m, n = len(a.xyz), len(b.xyz)
    assert out['src_corr'].shape == (m, 3) and out['tgt_corr'].shape == (n, 3)
    assert out['src_overlap'].shape == (m,) and out['tgt_overlap'].shape == (n,)
    assert out['src_feats'].shape == (m, model.cfg.d_model)
    assert out['transform'].shape == (4, 4)
    losses = model.loss(out, a, b, T)
    assert torch.isfinite(losses['loss'])
    assert 0.5 < float(losses['overlap_ratio']) <= 1.0
    losses['loss'].backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0


def test_matching_loss_rewards_logits_that_pick_the_true_partner():
    from ptt_ros.model.losses import logits_nce_loss
    rng = np.random.default_rng(0)
    y = torch.tensor(rng.uniform(-30, 30, (60, 3)))
    T = torch.eye(4, dtype=torch.float64)
    T[:3, 3] = torch.tensor([3.0, -1.0, 0.0])
    x = y[:40] - T[:3, 3]                               # x_i lands exactly on y_i
    truth = torch.full((40, 60), -5.0, dtype=torch.float64)
    truth[torch.arange(40), torch.arange(40)] = 5.0
    wrong = truth.roll(1, dims=1)
    right, off = logits_nce_loss(truth, x, y, T, 2.4, 2.4), logits_nce_loss(wrong, x, y, T, 2.4, 2.4)
    assert float(right) < 0.01 < 5.0 < float(off)


@pytest.mark.slow
def test_match_loss_enters_the_total_when_enabled():
    torch.manual_seed(0)
    cfg = PTTConfig.cpu()
    cfg.decoder, cfg.lambda_match = 'matching', 0.5
    model = PointTreeTransformer(cfg)
    src, tgt, T = scan_pair(6000, seed=4)
    a, b = model.prepare(src), model.prepare(tgt)
    losses = model.loss(model(a, b), a, b, T)
    rest = losses['overlap'] + losses['corr'] + cfg.lambda_feat * losses['feat']
    assert float(losses['match']) > 0
    assert torch.isclose(losses['loss'].detach(), rest + 0.5 * losses['match'], rtol=1e-5)
    assert 'match' not in PointTreeTransformer(PTTConfig.cpu()).loss(model(a, b), a, b, T)


@pytest.mark.slow
def test_model_is_deterministic_for_a_seed():
    src, tgt, _ = scan_pair(6000, seed=3)
    outs = []
    for _ in range(2):
        torch.manual_seed(42)
        model = PointTreeTransformer(PTTConfig.cpu())
        with torch.no_grad():
            outs.append(model(model.prepare(src), model.prepare(tgt)))
    for key in ('src_corr', 'tgt_overlap', 'transform'):
        assert torch.equal(outs[0][key], outs[1][key])


def test_standard_attention_variant_runs():
    cfg = PTTConfig.cpu()
    cfg.attention = 'standard'
    cfg.num_layers = 1
    model = PointTreeTransformer(cfg)
    src, tgt, _ = scan_pair(4000, seed=5)
    with torch.no_grad():
        out = model(model.prepare(src), model.prepare(tgt))
    assert torch.isfinite(out['transform']).all()


def test_cuda_request_fails_clearly_without_cuda():
    if torch.cuda.is_available():
        assert resolve_device('cuda').type == 'cuda'
        return
    with pytest.raises(UserError, match='CUDA is not available'):
        resolve_device('cuda')
    with pytest.raises(UserError, match='unknown device'):
        resolve_device('tpu')
    assert resolve_device('auto').type == 'cpu'


# ---- decoder ------------------------------------------------------------------------------------------------
def test_matching_decoder_moves_with_the_other_cloud():
    """'matching' takes its coordinates from the other cloud: moving Y rigidly moves corr_x by the same motion,
    and the MLP decoders do not have this property."""
    from ptt_ros.model.decoder import Decoder
    torch.manual_seed(0)
    fx, fy = torch.randn(50, 16), torch.randn(70, 16)
    xyz_x, xyz_y = torch.from_numpy(random_cloud(50, 1)), torch.from_numpy(random_cloud(70, 2))
    T = random_rigid(3).float()
    for kind, equivariant in (('matching', True), ('offsets', False)):
        dec = Decoder(16, 10.0, kind)
        corr_x, _, corr_y, _ = dec(fx, fy, xyz_x, xyz_y)
        moved_x, _, moved_y, _ = dec(fx, fy, xyz_x, apply_transform(T, xyz_y))
        assert torch.allclose(moved_x, apply_transform(T, corr_x), atol=1e-3) == equivariant, kind
        if equivariant:
            assert torch.allclose(moved_y, corr_y, atol=1e-4)   # it lies in x's frame, which did not move


def test_decoder_choice_and_the_legacy_field():
    assert PTTConfig.from_dict({'residual_coords': True}).decoder == 'offsets'
    assert PTTConfig.from_dict({'residual_coords': False}).decoder == 'coords'
    assert PTTConfig.from_dict({'local_stage': 3}).local_stages == (3,)
    assert PTTConfig.from_dict(PTTConfig(local_stages=(2, 3)).to_dict()).local_stages == (2, 3)
    with pytest.raises(ValueError, match='unknown decoder'):
        PointTreeTransformer(PTTConfig(decoder='mlp'))


def test_local_loss_trains_the_backbone_stage_the_registrar_matches():
    """With lambda_local the total holds the InfoNCE on the features of backbone stages local_stages, whose
    gradient reaches those stages and none after them; without it there is no such term."""
    torch.manual_seed(0)
    cfg = PTTConfig.cpu()
    cfg.lambda_local = 2.0
    model = PointTreeTransformer(cfg).train()
    src, tgt, T = scan_pair(6000, seed=4)
    a, b = model.prepare(src), model.prepare(tgt)
    out = model(a, b)
    assert [f.shape for f in out['src_local']] == [(len(a.pyramid.points[2]), cfg.backbone.widths[2])]
    losses = model.loss(out, a, b, T)
    rest = losses['overlap'] + losses['corr'] + cfg.lambda_feat * losses['feat']
    assert torch.isclose(losses['loss'].detach(), rest + 2.0 * losses['local'], rtol=1e-5)
    from ptt_ros.model.losses import local_match_loss
    model.zero_grad()
    local_match_loss(out['src_local'][0], out['tgt_local'][0], a.pyramid.points[2], b.pyramid.points[2], T.float(),
                     2.4, 0.1).backward()
    assert model.backbone.stages[2][0].conv.weight.grad.abs().sum() > 0
    assert model.backbone.stages[3][0].conv.weight.grad is None
    plain = PointTreeTransformer(PTTConfig.cpu()).train()
    assert 'local' not in plain.loss(plain(a, b), a, b, T)
    cfg.local_stages = (2, 3)
    both = PointTreeTransformer(cfg).train()
    out = both(a, b)
    assert [len(f) for f in out['src_local']] == [len(a.pyramid.points[2]), len(a.pyramid.points[3])]
    parts = [local_match_loss(out['src_local'][k], out['tgt_local'][k], a.pyramid.points[s], b.pyramid.points[s],
                              T.float(), 0.6 * 2 ** s, 0.1) for k, s in enumerate((2, 3))]
    assert torch.isclose(both.loss(out, a, b, T)['local'], sum(parts).detach(), rtol=1e-4)


def test_local_loss_rewards_features_that_tell_true_partners_apart():
    from ptt_ros.model.losses import local_match_loss
    rng = np.random.default_rng(0)
    y = torch.tensor(rng.uniform(-30, 30, (80, 3)))
    T = torch.eye(4, dtype=torch.float64)
    T[:3, 3] = torch.tensor([3.0, -1.0, 0.0])
    x = y - T[:3, 3]
    feats = torch.randn(80, 16, dtype=torch.float64)
    same = local_match_loss(feats, feats, x, y, T, 2.4, 0.1)
    shuffled = local_match_loss(feats, feats[torch.randperm(80)], x, y, T, 2.4, 0.1)
    assert float(same) < 0.5 < 2.0 < float(shuffled)


def matched_pair(attention_match):
    """(cfg, model, src ScanInput, tgt ScanInput, T, forward output) of a small pair under `attention_match`."""
    torch.manual_seed(0)
    cfg = PTTConfig.cpu()
    cfg.attention_match, cfg.lambda_attention = attention_match, 1.0
    model = PointTreeTransformer(cfg)
    src, tgt, T = scan_pair(4000, seed=6)
    a, b = model.prepare(src), model.prepare(tgt)
    return cfg, model, a, b, T, model(a, b)


def test_the_residual_match_holds_the_encoders_input_and_output_and_trains_both_sides():
    cfg, model, a, b, T, out = matched_pair('residual')
    d = cfg.d_model
    assert out['src_match'].shape == (len(out['src_xyz']), 2 * d)
    assert torch.allclose(out['src_match'][:, :d].norm(dim=1), torch.ones(len(out['src_xyz'])), atol=1e-5)
    torch.testing.assert_close(out['src_match'][:, d:], torch.nn.functional.normalize(out['src_feats'], dim=-1))
    loss = model.loss(out, a, b, T)
    loss['loss'].backward()
    assert float(loss['attention']) > 0
    assert model.encoder.self_layers[0].norm1.weight.grad.abs().sum() > 0   # the output's side learns
    cfg.attention_match = 'both'
    with pytest.raises(ValueError, match='attention_match'):
        PointTreeTransformer(cfg)


def test_the_stage_match_starts_as_the_last_stage_and_learns_the_lift():
    cfg, model, a, b, T, out = matched_pair('stage')
    assert out['src_match'].shape == (len(out['src_xyz']), cfg.backbone.widths[-1])
    torch.testing.assert_close(out['src_match'], model.last_stage(a))   # the lift starts at zero
    with torch.no_grad():   # given the projected features, as the Registrar hands them, the same match
        fa, fb = model.embed(a), model.embed(b)
        again = model(a, b, fa, fb)
    torch.testing.assert_close(again['tgt_match'], out['tgt_match'].detach())
    loss = model.loss(out, a, b, T)
    loss['loss'].backward()
    assert float(loss['attention']) > 0
    assert model.match_lift.weight.grad.abs().sum() > 0

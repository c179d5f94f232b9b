"""The encoder's positional settings: the geometric bias in every PTA layout, and what a motion of the sensor
changes in the encoder's output under each setting."""
import numpy as np
import pytest
import torch

from ptt_ros.model import PointTreeTransformer, PTTConfig
from ptt_ros.model import attention
from ptt_ros.model.attention import PointTreeAttention
from ptt_ros.model.encoder import TreeEncoder
from ptt_ros.model.positions import GeometricBias
from ptt_ros.model.tree import Tree, build_tree
from ptt_ros.geometry import rotation


def cloud(n, seed, extent=40.0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-extent, extent, (n, 3)).astype(np.float32)
    pts[:, 2] *= 0.1
    return pts


def trained_bias(num_heads, unit, seed=0):
    """A GeometricBias with random (non-zero) weights: a fresh one starts at zero."""
    torch.manual_seed(seed)
    geo = GeometricBias(num_heads, unit).double()
    torch.nn.init.normal_(geo.proj.weight, std=1.0)
    return geo


def double_tree(tree: Tree) -> Tree:
    return Tree([c.double() for c in tree.coords], tree.parent, tree.children, tree.voxel, tree.order)


def moved_tree(tree: Tree, yaw, shift) -> Tree:
    """The same tree (same topology) with every layer's coordinates turned by yaw about z and shifted."""
    R = torch.tensor(rotation(yaw), dtype=tree.coords[0].dtype)
    t = torch.tensor(shift, dtype=tree.coords[0].dtype)
    return Tree([c @ R.T + t for c in tree.coords], tree.parent, tree.children, tree.voxel, tree.order)


def test_a_fresh_geometric_bias_is_zero_and_depends_on_distance_and_height_only():
    geo = GeometricBias(4, 4.8).double()
    x = torch.randn(10, 3, dtype=torch.float64) * 20
    assert torch.count_nonzero(geo(x[:, None], x[None])) == 0
    geo = trained_bias(4, 4.8)
    bias = geo(x[:, None], x[None])
    assert bias.shape == (10, 10, 4) and bias.abs().max() > 1e-3
    R = torch.tensor(rotation(1.1), dtype=torch.float64)
    y = x @ R.T + torch.tensor([30.0, -7.0, 2.0], dtype=torch.float64)
    assert torch.allclose(geo(y[:, None], y[None]), bias, atol=1e-9)
    # height differences count: a pure tilt of the pair changes the bias
    z = x.clone()
    z[:, 2] = -z[:, 2]
    assert not torch.allclose(geo(z[:, None], z[None]), bias, atol=1e-3)


def test_the_geometric_bias_is_the_same_in_the_dense_and_grouped_layouts(monkeypatch):
    torch.manual_seed(3)
    d = 32
    tx = build_tree(cloud(300, 5), 8.0, 3)
    feats = [torch.randn(len(c), d, dtype=torch.float64) for c in tx.coords]
    pta = PointTreeAttention(d, 4, top_s=3).double()
    geo = trained_bias(4, 8.0)
    monkeypatch.setattr(attention, 'DENSE_LIMIT', 0)
    grouped = pta(tx, feats, tx, feats, cross=False, geometry=geo)
    monkeypatch.setattr(attention, 'DENSE_LIMIT', 1 << 30)
    dense = pta(tx, feats, tx, feats, cross=False, geometry=geo)
    plain = pta(tx, feats, tx, feats, cross=False)
    for a, b, c in zip(grouped, dense, plain):
        assert torch.allclose(a, b, atol=1e-10)
        assert not torch.allclose(a, c, atol=1e-4)   # the bias does change the attention


def test_pta_with_the_bias_equals_full_attention_with_it_when_s_covers_all_keys():
    torch.manual_seed(4)
    d = 32
    tx = build_tree(cloud(300, 1), 8.0, 3)
    feats = [torch.randn(len(c), d, dtype=torch.float64) for c in tx.coords]
    s = max(len(c) for c in tx.coords)
    pta = PointTreeAttention(d, 4, top_s=s, mode='pta').double()
    full = PointTreeAttention(d, 4, top_s=s, mode='full').double()
    full.load_state_dict(pta.state_dict())
    geo = trained_bias(4, 8.0)
    for a, b in zip(pta(tx, feats, tx, feats, cross=False, geometry=geo),
                    full(tx, feats, tx, feats, cross=False, geometry=geo)):
        assert torch.allclose(a, b, atol=1e-6)


@pytest.mark.parametrize('positional, invariant', [('geometric', True), ('none', True), ('sinusoidal', False)])
def test_a_turn_and_shift_of_one_scan_changes_the_encoder_output_only_with_absolute_positions(positional,
                                                                                              invariant):
    torch.manual_seed(5)
    d = 32
    enc = TreeEncoder(d, 4, 2, 3, 2, 'pta', positional, unit=8.0).double().eval()
    for layer in enc.self_layers:   # trained-like weights: a fresh bias is zero
        if layer.geometry is not None:
            torch.nn.init.normal_(layer.geometry.proj.weight, std=1.0)
    tx, ty = double_tree(build_tree(cloud(300, 7), 8.0, 3)), double_tree(build_tree(cloud(260, 8), 8.0, 3))
    fx = torch.randn(len(tx.coords[-1]), d, dtype=torch.float64)
    fy = torch.randn(len(ty.coords[-1]), d, dtype=torch.float64)
    with torch.no_grad():
        ox, oy = enc(fx, fy, tx, ty)
        mx, my = enc(fx, fy, moved_tree(tx, 2.0, [25.0, -10.0, 0.5]), ty)
    same = torch.allclose(ox, mx, atol=1e-8) and torch.allclose(oy, my, atol=1e-8)
    assert same == invariant


def test_the_encoder_keeps_the_dense_bases_of_a_pass_and_gives_what_recomputing_them_gives():
    """The self-attention layers of one encoder pass share each dense layer's geometric bases: the output is what
    each layer recomputing them gives, and gradients reach every layer's projection."""
    torch.manual_seed(6)
    d = 32
    enc = TreeEncoder(d, 4, 3, 3, 2, 'pta', 'geometric', unit=8.0).double()
    for layer in enc.self_layers:
        torch.nn.init.normal_(layer.geometry.proj.weight, std=1.0)
    tx, ty = double_tree(build_tree(cloud(300, 7), 8.0, 3)), double_tree(build_tree(cloud(260, 8), 8.0, 3))
    fx = torch.randn(len(tx.coords[-1]), d, dtype=torch.float64)
    fy = torch.randn(len(ty.coords[-1]), d, dtype=torch.float64)
    ox, oy = enc(fx, fy, tx, ty)
    rx, ry = fx, fy
    for self_layer, cross_layer in zip(enc.self_layers, enc.cross_layers):   # no bases kept: each recomputes
        rx, ry = self_layer(rx, ry, None, None, tx, ty, same=True)
        rx, ry = cross_layer(rx, ry, None, None, tx, ty, same=False)
    assert torch.allclose(ox, rx, atol=1e-12) and torch.allclose(oy, ry, atol=1e-12)
    (ox.square().sum() + oy.square().sum()).backward()
    assert all(layer.geometry.proj.weight.grad.abs().max() > 0 for layer in enc.self_layers)


def test_unknown_positional_setting_is_refused():
    cfg = PTTConfig.cpu()
    cfg.positional = 'absolute'
    with pytest.raises(ValueError, match='positional'):
        PointTreeTransformer(cfg)


def test_the_attention_loss_enters_the_total_and_rewards_true_partners():
    cfg = PTTConfig.cpu()
    cfg.positional, cfg.lambda_attention, cfg.decoder = 'geometric', 1.0, 'matching'
    model = PointTreeTransformer(cfg)
    pts = cloud(6000, 9)
    a, b = model.prepare(pts), model.prepare(pts + np.float32([1.0, 0.0, 0.0]))
    T = torch.eye(4)
    T[0, 3] = 1.0
    out = model(a, b)
    losses = model.loss(out, a, b, T)
    assert 'attention' in losses and torch.isfinite(losses['attention'])
    # features equal at true partners score better than shuffled ones
    from ptt_ros.model.losses import local_match_loss
    xyz = out['src_xyz']
    f = torch.randn(len(xyz), 16)
    moved = xyz + torch.tensor([1.0, 0.0, 0.0])
    good = local_match_loss(f, f, xyz, moved, T, cfg.m, 0.1)
    bad = local_match_loss(f, f[torch.randperm(len(f))], xyz, moved, T, cfg.m, 0.1)
    assert good < bad

"""Time and peak memory of one cross-attention step: Point Tree Attention vs standard attention.

Standard attention is measured fused (F.scaled_dot_product_attention) and explicit (softmax(QK^T)V with the map
materialised, as the paper measured it). Each measurement runs in a fresh subprocess so the peak RSS is its own.

    .venv/bin/python bench/attention_scaling.py [--sizes 1000 2000 4000 8000 16000] [--json out.json]
"""
import argparse
import json
import math
import resource
import statistics
import subprocess
import sys
import time

D, HEADS, LAYERS, TOP_S = 128, 8, 3, 8
EXPLICIT_LIMIT_GB = 16.0


def make_inputs(n, seed):
    """A LiDAR-like cloud of n points (ground + walls) and its 3-layer tree with ~8 children per parent."""
    import numpy as np
    import torch
    from ptt_ros.model.tree import build_tree
    rng = np.random.default_rng(seed)
    extent = 60.0
    pts = np.c_[rng.uniform(-extent, extent, (n, 2)), rng.uniform(-2, 6, n)].astype(np.float32)
    # voxel so that a middle-layer node holds about 8 points (and a coarse node about 8 middle nodes)
    voxel = ((2 * extent) ** 2 * 8.0 * 8 / n) ** (1 / 3)
    tree = build_tree(pts, voxel, LAYERS, group_factor=2)
    feats = [torch.randn(len(c), D) for c in tree.coords]
    return tree, feats


def run_one(method, n, repeats):
    import torch
    import torch.nn.functional as F
    from ptt_ros.model.attention import MultiHeadAttention, PointTreeAttention
    torch.set_num_threads(2)
    torch.manual_seed(0)
    tx, fx = make_inputs(n, 1)
    ty, fy = make_inputs(n, 2)
    pta = PointTreeAttention(D, HEADS, TOP_S)
    mha = MultiHeadAttention(D, HEADS)

    def explicit(xq, xk):
        q, k, v = (mha.split(p(x)).transpose(0, 1) for p, x in ((mha.q, xq), (mha.k, xk), (mha.v, xk)))
        attn = torch.softmax(q @ k.transpose(1, 2) / math.sqrt(mha.dh), dim=-1)
        return mha.out((attn @ v).transpose(0, 1).flatten(1))

    steps = {
        'pta': lambda: pta(tx, fx, ty, fy),
        'fused': lambda: (mha.full(fx[-1], fy[-1])[0], mha.full(fy[-1], fx[-1])[0]),
        'explicit': lambda: (explicit(fx[-1], fy[-1]), explicit(fy[-1], fx[-1])),
    }
    step = steps[method]
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    times = []
    with torch.no_grad():
        for _ in range(repeats + 1):
            t0 = time.perf_counter()
            step()
            times.append((time.perf_counter() - t0) * 1e3)
    peak_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) / 1024
    del F
    print(json.dumps({'ms': statistics.median(times[1:]), 'mb': max(peak_mb, 0.0)}))


def measure(method, n, repeats):
    out = subprocess.run([sys.executable, __file__, '--child', method, str(n), str(repeats)],
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f'{method} at n={n} failed: {out.stderr[-800:]}')
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    if len(sys.argv) > 1 and sys.argv[1] == '--child':
        run_one(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', type=int, nargs='+', default=[1000, 2000, 4000, 8000, 16000])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--json', help='write the rows to this JSON file')
    args = parser.parse_args()
    rows = []
    print(f'one cross-attention step (both directions), D={D}, {HEADS} heads, {LAYERS}-layer tree, S={TOP_S}, '
          f'2 threads, median of {args.repeats}')
    print(f"{'n':>7} {'pta_ms':>9} {'pta_mb':>8} {'fused_ms':>9} {'fused_mb':>9} {'explicit_ms':>12} "
          f"{'explicit_mb':>12}")
    for n in args.sizes:
        row = {'n': n}
        for method in ('pta', 'fused', 'explicit'):
            map_gb = 2 * HEADS * n * n * 4 * 2 / 1e9   # two directions, map and its softmax
            if method == 'explicit' and map_gb > EXPLICIT_LIMIT_GB:
                row['explicit_ms'] = row['explicit_mb'] = None
                continue
            m = measure(method, n, args.repeats)
            row[f'{method}_ms'], row[f'{method}_mb'] = round(m['ms'], 2), round(m['mb'], 1)
        rows.append(row)
        fmt = lambda v, w: f'{v:>{w}.1f}' if v is not None else f"{'-':>{w}}"  # noqa: E731
        print(f"{n:>7} {fmt(row['pta_ms'], 9)} {fmt(row['pta_mb'], 8)} {fmt(row['fused_ms'], 9)} "
              f"{fmt(row['fused_mb'], 9)} {fmt(row['explicit_ms'], 12)} {fmt(row['explicit_mb'], 12)}")
    if args.json:
        with open(args.json, 'w') as handle:
            json.dump({'rows': rows}, handle, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())

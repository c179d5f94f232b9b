"""PNG plots of an evaluation and of one registration (matplotlib, Agg backend: no display needed)."""
import matplotlib

matplotlib.use('Agg')
import matplotlib.ticker  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_trajectories(path, trajectories):
    """Top view (x, y) of every trajectory (F, 4, 4); 'ground truth' drawn in black."""
    fig, ax = plt.subplots(figsize=(7, 6))
    for name, poses in trajectories.items():
        xyz = np.asarray(poses)[:, :3, 3]
        style = dict(color='black', linewidth=2.0, linestyle='--') if name == 'ground truth' else dict(linewidth=1.3)
        ax.plot(xyz[:, 0], xyz[:, 1], label=name, **style)
        ax.plot(xyz[-1, 0], xyz[-1, 1], marker='o', markersize=4, color=ax.lines[-1].get_color())
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_title('trajectories (first evaluated frame = origin)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_errors(path, pair_errors, thresholds):
    """Per-pair RRE and RTE of every method, with the success thresholds as dashed lines."""
    fig, (ax_r, ax_t) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for name, (rre, rte, _) in pair_errors.items():
        ax_r.plot(np.arange(len(rre)), rre, marker='.', linewidth=1.0, label=name)
        ax_t.plot(np.arange(len(rte)), rte, marker='.', linewidth=1.0, label=name)
    for ax, limit, label in ((ax_r, thresholds['rre_max_deg'], 'RRE (deg)'), (ax_t, thresholds['rte_max_m'],
                                                                                'RTE (m)')):
        ax.axhline(limit, color='grey', linestyle='--', linewidth=0.8)
        ax.set_yscale('symlog', linthresh=max(limit / 100, 1e-3))
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    ax_r.legend()
    ax_r.set_title('per-pair errors (dashed: success threshold)')
    ax_t.set_xlabel('pair')
    ax_t.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


REGISTRATION_FIGSIZE, REGISTRATION_DPI = (10, 12), 100   # inches, dots an inch: a 1000 x 1200 px picture
DRAWN_POINTS = 60_000    # a cloud is subsampled to this many points for drawing (a map tile has millions)
SIDE_SLICE = 4.0         # m either side of the source's sensor that the side view shows


def plot_registration(path, target, target_overlap, source, source_overlap, sensor, title):
    """Top-down view and a side view (a slice through the sensor along x) of the target (N, 3) and the moved
    source (M, 3), both in the target frame, each point shaded by its overlap score (0..1, or None: one shade).
    sensor (3,): the source's sensor position in the target frame. The views span the moved source (a map tile
    target is shown around it)."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LinearSegmentedColormap, Normalize

    rng = np.random.default_rng(0)
    low, high = source[:, :2].min(axis=0) - 10.0, source[:, :2].max(axis=0) + 10.0
    inside = np.all((target[:, :2] >= low) & (target[:, :2] <= high), axis=1)
    clouds = []
    # pale for no overlap, saturated for full overlap; the two hues stay apart at both ends
    for name, points, overlap, colours in (('target', target[inside], _pick(target_overlap, inside),
                                            ('#c6dbef', '#08519c')),
                                           ('source', source, source_overlap, ('#fdd0a2', '#d94801'))):
        keep = rng.permutation(len(points))[:DRAWN_POINTS]
        shade = np.full(len(keep), 0.6) if overlap is None else np.asarray(overlap, dtype=np.float64)[keep]
        clouds.append((name, points[keep], shade, LinearSegmentedColormap.from_list(name, colours),
                       overlap is None))
    fig, (top, side) = plt.subplots(2, 1, figsize=REGISTRATION_FIGSIZE, gridspec_kw=dict(height_ratios=[3, 1]),
                                    layout='constrained')
    band_z = []
    for name, points, shade, cmap, unshaded in clouds:
        style = dict(cmap=cmap, norm=Normalize(0.0, 1.0), s=0.6, linewidths=0, rasterized=True)
        top.scatter(points[:, 0], points[:, 1], c=shade, **style)
        band = np.abs(points[:, 1] - sensor[1]) <= SIDE_SLICE
        side.scatter(points[band, 0], points[band, 2], c=shade[band], **style)
        band_z.append(points[band, 2])
        bar = fig.colorbar(ScalarMappable(Normalize(0.0, 1.0), cmap), ax=top, location='right', fraction=0.025,
                           pad=0.01, aspect=40)
        bar.set_label(f'{name} overlap score' + (' (not computed)' if unshaded else ''), fontsize=8)
    top.plot(*sensor[:2], marker='+', color='black', markersize=12)
    top.set_xlim(low[0], high[0])
    top.set_ylim(low[1], high[1])
    top.set_aspect('equal')
    top.set_xlabel('x (m)')
    top.set_ylabel('y (m)')
    top.set_title(title, fontsize=10)
    side.set_xlim(low[0], high[0])
    band_z = np.concatenate(band_z)
    if len(band_z):   # a few stray points far below or above would squash the street into a line
        z_low, z_high = np.percentile(band_z, [0.5, 99.5])
        side.set_ylim(z_low - 1.0, z_high + 1.0)
    side.set_xlabel('x (m)')
    side.set_ylabel('z (m)')
    side.set_title(f'side view: the points within {SIDE_SLICE:g} m of y = {sensor[1]:.1f} m (blue: target, orange: '
                   'source)', fontsize=9)
    for ax in (top, side):
        ax.grid(True, alpha=0.3)
    fig.savefig(path, dpi=REGISTRATION_DPI)
    plt.close(fig)


def _pick(values, mask):
    return None if values is None else np.asarray(values)[mask]

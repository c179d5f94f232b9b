"""PNG plots of an evaluation (matplotlib, Agg backend: no display needed)."""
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

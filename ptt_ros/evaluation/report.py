"""`ptt eval` outputs: metrics.json, pairs.csv, trajectories (KITTI + TUM), report.md and plots, written atomically.

Everything goes to a hidden staging folder first and is moved into the output folder only when all of it was
written, so a failed run leaves nothing half-written.
"""
import csv
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from ptt_ros.errors import UserError
from ptt_ros.evaluation.trajectory import write_kitti, write_tum

# (metrics.json key, row label, format) of the report table
TABLE_ROWS = (
    ('pairs', 'pairs', '{:d}'),
    ('RR', 'RR (%)', 'pct'),
    ('RRE_deg', 'RRE mean (deg)', '{:.3f}'),
    ('RTE_m', 'RTE mean (m)', '{:.3f}'),
    ('RRE_deg_median', 'RRE median (deg)', '{:.3f}'),
    ('RTE_m_median', 'RTE median (m)', '{:.3f}'),
    ('t_rel_pct', 't_rel (%)', '{:.2f}'),
    ('r_rel_deg_per_100m', 'r_rel (deg/100 m)', '{:.3f}'),
    ('ate_rmse_m', 'ATE RMSE (m)', '{:.3f}'),
    ('rpe_trans_rmse_m', 'RPE trans RMSE (m)', '{:.3f}'),
    ('latency_ms_median', 'latency median (ms)', '{:.1f}'),
    ('failures_flagged', 'failures flagged', '{:d}'),
    ('accepted_right', 'accepted, right', '{:d}'),
    ('accepted_wrong', 'accepted, wrong', '{:d}'),
    ('negatives', 'negative pairs (--negatives)', '{:d}'),
    ('negatives_rejected', 'negatives rejected', '{:d}'),
)
OPTIONAL_ROWS = ('negatives', 'negatives_rejected')   # shown only when some method has them


def check_output_dir(path):
    """An output folder path: not empty, not an existing file."""
    if path is None or str(path).strip() == '':
        raise UserError('the output folder path (--out) is empty')
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f'{path} exists and is not a folder')
    return path


@contextmanager
def staged_output_dir(path):
    """Yield a staging folder; on success its files move into `path` (created, parents too), else it is removed."""
    path = check_output_dir(path)
    anchor = path.parent
    while not anchor.exists():
        anchor = anchor.parent
    staging = Path(tempfile.mkdtemp(prefix=f'.{path.name}.partial-', dir=anchor))
    try:
        yield staging
        path.mkdir(parents=True, exist_ok=True)
        for item in sorted(staging.iterdir()):
            os.replace(item, path / item.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _cell(value, fmt):
    if value is None:
        return 'n/a'
    if fmt == 'pct':
        return f'{100 * value:.1f}'
    return fmt.format(value)


def format_table(methods):
    """Markdown table, one column a method, one row a metric."""
    names = list(methods)
    lines = ['| metric | ' + ' | '.join(names) + ' |', '|---|' + '---:|' * len(names)]
    for key, label, fmt in TABLE_ROWS:
        if key in OPTIONAL_ROWS and all(methods[n].get(key) is None for n in names):
            continue
        lines.append(f'| {label} | ' + ' | '.join(_cell(methods[n].get(key), fmt) for n in names) + ' |')
    return '\n'.join(lines)


def file_stem(name):
    """A method name as a file name part ('ptt+gicp' stays, anything odd becomes '_')."""
    return ''.join(c if c.isalnum() or c in '+-_.' else '_' for c in name)


def write_outputs(staging, info, evaluation, scores, method_notes):
    """Write every output file into the staging folder. `info`: metrics.json's header ('input', 'pairs', ...)."""
    staging = Path(staging)
    metrics = dict(info)
    metrics['frames'] = int(len(evaluation.indices))
    metrics['distance_m'] = scores.distance_m
    metrics['notes'] = scores.notes
    metrics['methods'] = scores.methods
    (staging / 'metrics.json').write_text(json.dumps(metrics, indent=2) + '\n')
    stamps_s = evaluation.stamps_ns / 1e9
    for name, poses in scores.trajectories.items():
        stem = 'gt' if name == 'ground truth' else file_stem(name)
        write_kitti(staging / f'{stem}_kitti.txt', poses)
        write_tum(staging / f'{stem}_tum.txt', stamps_s, poses)
    _write_pairs_csv(staging / 'pairs.csv', evaluation, scores)
    from ptt_ros.evaluation.plots import plot_errors, plot_trajectories
    plot_trajectories(staging / 'trajectories.png', scores.trajectories)
    plot_errors(staging / 'errors.png', scores.pair_errors, info['thresholds'])
    (staging / 'report.md').write_text(_report_text(metrics, method_notes, list(scores.trajectories)))


def _write_pairs_csv(path, evaluation, scores):
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['method', 'pair', 'target_index', 'source_index', 'target_stamp_s', 'source_stamp_s',
                         'rre_deg', 'rte_m', 'success', 'flagged', 'latency_ms'])
        idx, stamps = evaluation.indices, evaluation.stamps_ns
        for name, (rre, rte, success) in scores.pair_errors.items():
            run = evaluation.runs[name]
            for k in range(len(rre)):
                writer.writerow([name, k, int(idx[k]), int(idx[k + 1]), f'{stamps[k] / 1e9:.9f}',
                                 f'{stamps[k + 1] / 1e9:.9f}', f'{rre[k]:.6f}', f'{rte[k]:.6f}', int(success[k]),
                                 int(run.flagged[k]), f'{run.latency_ms[k]:.3f}'])


def _report_text(metrics, method_notes, trajectory_names):
    thresholds = metrics['thresholds']
    lines = [
        '# Registration evaluation', '',
        f'- input: {metrics["input"]}',
        f'- pairs: {metrics["pairs_description"]} ({metrics["frames"]} frames, '
        f'{metrics["frames"] - 1} pairs, {metrics["distance_m"]:.1f} m driven)',
        f'- success (RR): RRE < {thresholds["rre_max_deg"]:g} deg and RTE < {thresholds["rte_max_m"]:g} m; '
        f'RRE/RTE means and medians are over successful pairs',
        '- t_rel / r_rel: KITTI odometry benchmark segment errors (100-800 m); ATE: RMSE after rigid alignment; '
        'RPE: consecutive evaluated frames', '',
        format_table(metrics['methods']), '',
    ]
    notes = list(metrics['notes']) + [f'{name}: {text}' for name, text in method_notes.items()]
    if notes:
        lines += ['## Notes', ''] + [f'- {n}' for n in notes] + ['']
    lines += ['## Plots', '', '![trajectories](trajectories.png)', '', '![per-pair errors](errors.png)', '',
              '## Files', '',
              '- `metrics.json`: the numbers above; `pairs.csv`: per-pair errors, flags and latencies',
              '- trajectories in KITTI and TUM formats (evo reads both, e.g. '
              '`evo_ape kitti gt_kitti.txt ' + file_stem(trajectory_names[-1]) + '_kitti.txt -a`): ' +
              ', '.join(f'`{"gt" if n == "ground truth" else file_stem(n)}_{{kitti,tum}}.txt`'
                        for n in trajectory_names), '']
    return '\n'.join(lines)

"""The node benches' step scores: a step is measured from the last scan the node did not flag."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
from recording_replay import jump_recovery, step_scores  # noqa: E402


def along_x(xs):
    """(F, 4, 4) poses at x = xs on a straight line."""
    poses = np.tile(np.eye(4), (len(xs), 1, 1))
    poses[:, 0, 3] = xs
    return poses


def test_a_scan_after_a_fallback_is_scored_from_the_pose_before_it():
    reference = along_x([0.0, 1.0, 2.0, 30.0, 31.0])
    poses = list(along_x([0.0, 1.0, 2.0, 3.0, 31.0]))  # scan 3 fell back (3 m), scan 4 re-anchored right
    steps = step_scores(poses, reference, [False, False, False, True, False])
    assert steps['steps'] == 4 and steps['registered'] == 3 and steps['flagged'] == 1
    assert steps['silent_wrong'] == 0
    assert jump_recovery(poses, reference, [False, False, False, True, False], at=3) == dict(
        recovered_after=2, wrong_accepted=False)


def test_a_wrong_step_the_node_did_not_flag_is_silent():
    reference = along_x([0.0, 1.0, 2.0, 30.0, 31.0])
    poses = list(along_x([0.0, 1.0, 2.0, 3.0, 4.0]))  # the jump missed and nothing flagged
    steps = step_scores(poses, reference, [False] * 5)
    assert steps['silent_wrong'] == 1 and steps['wrong_steps'] == [3]
    poses[1] = None  # an unanswered scan: the step into scan 2 starts at scan 0
    assert step_scores(poses, reference, [False] * 5)['steps'] == 3

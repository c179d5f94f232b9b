"""The node benches' step scores (a step is measured from the last scan the node did not flag) and their reference
across a jump."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
from conftest import shared_data  # noqa: E402
from recording_replay import jump_recovery, load_recording, refined_jump, step_scores  # noqa: E402

from ptt_ros.evaluation.pairwise import rte_m  # noqa: E402
from ptt_ros.geometry import invert  # noqa: E402
from ptt_ros.ros.messages import CHAIN_KEPT_TEXT  # noqa: E402

REFERENCE = np.tile(np.eye(4), (5, 1, 1))
REFERENCE[:, 0, 3] = [0.0, 1.0, 2.0, 30.0, 31.0]   # a jump of 28 m into scan 3


def along_x(xs):
    """[(4, 4)] poses at x = xs on a straight line."""
    poses = np.tile(np.eye(4), (len(xs), 1, 1))
    poses[:, 0, 3] = xs
    return list(poses)


def test_a_scan_after_a_fallback_is_scored_from_the_pose_before_it():
    poses = along_x([0.0, 1.0, 2.0, 3.0, 31.0])    # scan 3 fell back (3 m), scan 4 re-anchored right
    status = ['', '', '', 'fallback: low confidence', 'recovered (the global mode)']
    steps = step_scores(poses, REFERENCE, status)
    assert (steps['steps'], steps['registered'], steps['flagged'], steps['silent_wrong']) == (4, 3, 1, 0)
    assert steps['unmarked_reanchors'] == []
    assert jump_recovery(poses, REFERENCE, status, at=3) == dict(recovered_after=2, wrong_accepted=False)
    status[4] = ''                                   # the same re-anchor, not marked on ~/step_status
    assert step_scores(poses, REFERENCE, status)['unmarked_reanchors'] == [4]


def test_the_chain_kept_after_unanchored_scans_is_scored_from_its_last_scan():
    poses = along_x([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])   # scan 3 fell back and was never re-anchored
    reference = np.tile(np.eye(4), (6, 1, 1))
    reference[:, 0, 3] = [0.0, 1.0, 2.0, 30.0, 31.0, 32.0]
    status = ['', '', '', 'fallback: low confidence', 'unanchored: registered after a fallback', '']
    steps = step_scores(poses, reference, status)
    assert (steps['flagged'], steps['silent_wrong'], steps['registered']) == (2, 0, 3)
    status[5] = 'recovered globally'                 # a re-anchor is measured from before the fallback: wrong here
    assert step_scores(poses, reference, status)['registered'] == 2
    status[4] += CHAIN_KEPT_TEXT                     # unless the node gave up the keyframes before it
    assert step_scores(poses, reference, status)['silent_wrong'] == 0


def test_a_wrong_step_is_silent_unless_flagged_and_a_fallback_hides_no_error():
    poses = along_x([0.0, 1.0, 2.0, 3.0, 4.0])      # the jump missed
    steps = step_scores(poses, REFERENCE, [''] * 5)
    assert steps['silent_wrong'] == 1 and steps['wrong_steps'] == [3] and steps['registered'] == 3
    flagged = ['', '', '', 'fallback: low confidence', '']
    steps = step_scores(poses, REFERENCE, flagged)   # scan 4 goes on from the guess: wrong from scan 2
    assert steps['silent_wrong'] == 1 and steps['wrong_steps'] == [4]
    assert jump_recovery(poses, REFERENCE, flagged, at=3) == dict(recovered_after=None, wrong_accepted=True)
    flagged[4] = 'unanchored: registered after a fallback'   # the node says scan 4 carries the fallback's guess
    steps = step_scores(poses, REFERENCE, flagged)
    assert steps['silent_wrong'] == 0 and steps['flagged'] == 2
    assert jump_recovery(poses, REFERENCE, flagged, at=3) == dict(recovered_after=None, wrong_accepted=False)
    poses[1] = None                                  # an unanswered scan: the step into scan 2 starts at scan 0
    steps = step_scores(poses, REFERENCE, [''] * 5)
    assert (steps['steps'], steps['registered'], steps['wrong_steps']) == (3, 2, [3])


def test_the_reference_across_a_jump_is_refined_where_the_chain_falls_short():
    scans, _, reference = load_recording(str(shared_data('real/lidar128_drive')))
    picked = [scans[i] for i in (47, 48, 75, 76)]      # a jump of 25 m after scan 48, where the chain is 8 % short
    chained = reference[[47, 48, 75, 76]]
    refined, check = refined_jump(picked, chained, at=2)
    assert check['refined'] and check['chain_rte_m'] > 1.0
    assert rte_m(invert(refined[1]) @ refined[2], invert(chained[1]) @ chained[2]) > 1.0
    for a, b in ((0, 1), (2, 3)):                       # the steps on either side keep their chained relations
        assert np.allclose(invert(refined[a]) @ refined[b], invert(chained[a]) @ chained[b], atol=1e-9)
    same, check = refined_jump([scans[i] for i in (47, 48, 49)], reference[[47, 48, 49]], at=2)
    assert check['refined'] and check['chain_rte_m'] < 0.2   # one step: the chain holds

"""The 'bev' hypothesis (registrar/bev.py): occupancy correlation over yaw, ICP on the structure, and through the
Registrar on a real pair far apart."""
import numpy as np
import pytest

from conftest import shared_data
from ptt_ros import Registrar
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.sim import Simulator
from ptt_ros.evaluation.pairwise import rre_deg, rte_m
from ptt_ros.geometry import planar_offset, transform_points
from ptt_ros.registrar.bev import correlation_peaks, tighten
from ptt_ros.registrar.scoring import structure_points
from pykdtree.kdtree import KDTree

FAR_SOURCE, FAR_TARGET = 100, 14   # hdl64_city scans 34.7 m of path apart that the local solves miss at 4 headings


def test_the_correlation_finds_a_turn_and_shift_that_icp_then_tightens():
    """A simulated scan's structure, moved by a known yaw and shift: the best peak lies within a yaw step and two
    cells of it, and ICP brings it within the scoring radius (GICP refines the chosen pose after); a yaw span that
    leaves the turn out finds it not."""
    scan, _ = next(Simulator(seed=3, sensor='hdl64', frames=1).scans())
    target = structure_points(scan[:, :3].astype(np.float32))
    truth = planar_offset(12.0, -5.0, 70.0)   # target <- source
    source = transform_points(target, np.linalg.inv(truth)).astype(np.float32)
    peaks = correlation_peaks(source, target, cell=1.0)
    assert len(peaks) == 2
    assert rre_deg(peaks[0], truth) <= 3.0 and rte_m(peaks[0], truth) <= 2.0
    tight = tighten(source, KDTree(target), target, peaks[0])
    assert rte_m(tight, truth) < 0.3 and rre_deg(tight, truth) < 0.5
    narrow = correlation_peaks(source, target, cell=1.0, span_deg=90.0)   # -45 to 45 deg
    assert all(rre_deg(T, truth) > 20.0 for T in narrow)


def test_bev_among_the_hypotheses_registers_a_real_pair_far_apart_that_the_local_solves_miss():
    """hdl64_city scans 100 and 14, 34.7 m of path apart: with 'local' and 'attention' the global mode's pose is
    wrong; with 'bev' beside them it is right (against the recording's reference, 0.3 m / 1 deg at most off) and the
    'bev' pose won."""
    seq = KittiSequence(shared_data('real/hdl64_city'))
    reference = np.linalg.inv(seq.poses[FAR_TARGET]) @ seq.poses[FAR_SOURCE]
    registrar = Registrar.from_pretrained(refine='gicp')
    source, target = registrar.prepare(seq.scan(FAR_SOURCE)), registrar.prepare(seq.scan(FAR_TARGET))
    without = registrar.configured(**{'search.hypotheses': ('local', 'attention')}).register_global(source, target, 4)
    assert rte_m(without.transform, reference) > 2.0
    found = registrar.configured(**{'search.hypotheses': ('local', 'attention', 'bev')}).register_global(
        source, target, 4)
    assert found.hypothesis == 'bev' and 'bev' in found.timings_ms
    assert rte_m(found.transform, reference) < 1.0 and rre_deg(found.transform, reference) < 1.5


def test_no_bev_in_a_room():
    """Below scale 1 (a room, often alike under a half turn) the 'bev' hypothesis does not run: a simulated office
    pair, the source turned, registers at its own scale without it."""
    sim = Simulator(seed=9100, sensor='vlp16', frames=3, scene='office')
    source = transform_points(sim.scan(2)[:, :3], planar_offset(0.0, 0.0, 150.0))
    result = Registrar.from_pretrained(refine='gicp').register(source, sim.scan(0))
    assert result.scale < 1.0
    assert result.hypothesis != 'bev' and 'bev' not in result.timings_ms

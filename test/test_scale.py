"""The Registrar's scale from the data (registrar/scale.py) and the domain's view (coverage) gate, on simulated
indoor scans and real street scans."""
from dataclasses import replace

import numpy as np
import pytest

from conftest import shared_data
from ptt_ros import Registrar
from ptt_ros.data.clouds import read_cloud
from ptt_ros.data.sim import Simulator
from ptt_ros.evaluation.pairwise import rre_deg, rte_m
from ptt_ros.geometry import rotation
from ptt_ros.registrar.config import RegistrarConfig
from ptt_ros.registrar.domain import Domain, scan_coverage
from ptt_ros.registrar.scale import LENGTHS, LEVELS, level, scaled


def test_a_scan_takes_the_largest_level_under_its_extent_and_every_length_follows():
    assert level(20.0) == level(8.0) == 1.0
    assert level(4.0) == 0.5 and level(3.5) == 0.3536 and level(0.5) == LEVELS[-1]
    config = RegistrarConfig()
    assert scaled(config, 1.0) is config
    half = scaled(config, 0.5)
    for section, name in LENGTHS:
        before, after = getattr(getattr(config, section), name), getattr(getattr(half, section), name)
        assert np.allclose(np.asarray(after), np.asarray(before) * 0.5), (section, name)
    # the search's one length is bev_cell, checked above
    assert half.gates == config.gates and replace(half.search, bev_cell=config.search.bev_cell) == config.search
    assert half.local.min_inliers == config.local.min_inliers


def test_the_domain_rejects_a_narrow_view_and_keeps_a_full_one():
    rng = np.random.default_rng(0)
    around = rng.uniform(-30, 30, (4000, 3))
    ahead = around[np.abs(np.arctan2(around[:, 1], np.abs(around[:, 0]) + 1e-9)) < np.radians(35)]
    ahead = ahead[ahead[:, 0] > 0]
    assert scan_coverage(around) == 1.0 and scan_coverage(ahead) < 0.25
    domain = Domain.fitted([around])
    assert domain.outside(20.0, 3.0, 'source', scan_coverage(around)) == ''
    assert 'of the horizon' in domain.outside(20.0, 3.0, 'source', scan_coverage(ahead))
    assert domain.outside(20.0, 0.0, 'source', scan_coverage(ahead)) == ''


@pytest.fixture(scope='module')
def office():
    """(source turned by 120 deg, target, T_target_source) 6 frames apart in a simulated office."""
    sim = Simulator(seed=8, sensor='os0-128', frames=40, scene='office')
    M = np.eye(4)
    M[:3, :3] = rotation(np.radians(120.0))
    src = sim.scan(26)[:, :3] @ M[:3, :3].T
    return src, sim.scan(20), sim.relative_pose(20, 26) @ np.linalg.inv(M)


@pytest.mark.slow
def test_an_office_pair_registers_at_its_own_scale_or_a_fixed_one(office):
    src, tgt, T = office
    result = Registrar.from_pretrained().register(src, tgt)
    assert result.scale < 1.0 and result.success, result.reason
    assert rte_m(result.transform, T) < 0.1 and rre_deg(result.transform, T) < 1.0
    assert result.timings_ms['headings'] == Registrar.from_pretrained().config.search.room_headings
    fixed = Registrar.from_pretrained(**{'preprocess.scale': 0.5}).register(src, tgt)
    assert fixed.scale == 0.5 and fixed.success and rte_m(fixed.transform, T) < 0.1


@pytest.mark.slow
def test_scans_prepared_at_other_scales_register_at_the_targets(office):
    src, tgt, T = office
    registrar = Registrar.from_pretrained()
    source, target = registrar.prepare(src), registrar.prepare(tgt, scale=0.25)
    assert source.scale > 0.25 and target.scale == 0.25
    result = registrar.register_prepared(source, target)
    assert result.scale == 0.25 and rte_m(result.transform, T) < 0.2, result.reason
    # a target coarser than its source: register() grids both again from their raw points, at the finer scale
    coarse = Registrar.from_pretrained(**{'preprocess.scale': 1.0}).prepare(tgt)
    assert coarse.scale == 1.0 and registrar.register(src, tgt).scale == source.scale


@pytest.mark.slow
def test_street_scans_keep_scale_one_and_a_solid_state_view_is_rejected():
    folder = shared_data('velodyne32_pair')
    registrar = Registrar.from_pretrained()
    result = registrar.register(read_cloud(folder / 'source.ply'), read_cloud(folder / 'target.ply'))
    assert result.success and result.scale == 1.0
    sim = Simulator(seed=8, sensor='mid70', frames=12, scene='warehouse')
    rosette = registrar.register(sim.scan(10), sim.scan(0))
    assert not rosette.success and rosette.rejection == 'out_of_domain' and 'of the horizon' in rosette.reason

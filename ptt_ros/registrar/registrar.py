"""Registrar: the one entry point every tool uses.

points -> preprocess -> prepared scan (backbone features, cached per scan) -> estimate (the local hypothesis:
backbone matches through a robust solver; the prior; the decoder's pose where the encoder and decoder run; scored
by structure alignment) -> heading search (global registration) -> fine correction -> degeneracy and
landmarks -> GICP refinement -> gates -> RegistrationResult; without a prior, an unsure one-start result is searched
again at the other headings, the more confident result kept.
"""
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from ptt_ros.errors import UserError
from ptt_ros.geometry import transform_points
from ptt_ros.model import prepare_scan
from ptt_ros.model.network import at_grid, first_grid
from ptt_ros.model.device import resolve_device
from ptt_ros.registrar import evidence, refine, search
from ptt_ros.registrar.calibration import Uncalibrated, calibration_path, load_calibrations, load_domain
from ptt_ros.registrar.config import RegistrarConfig, expand_options
from ptt_ros.registrar.domain import scan_extent
from ptt_ros.registrar.estimate import BevSearch, estimate, geometric_hypotheses
from ptt_ros.registrar.fine import fine_correction
from ptt_ros.registrar.finish import finish
from ptt_ros.registrar.preprocess import preprocess
from ptt_ros.registrar.prior_first import try_prior
from ptt_ros.registrar.result import RegistrationResult, from_start
from ptt_ros.registrar.scale import level, scaled
from ptt_ros.registrar.scan import PreparedScan
from ptt_ros.registrar.scoring import Scorer


MIN_POINTS = 100   # preprocessed points a scan needs


class Registrar:
    """Registers LiDAR scans with a PointTreeTransformer `model` under a RegistrarConfig.

    Registrar(model, config, **options): options are settings by from_pretrained's names (refine='none',
    headings=4, ...) or as 'section.field', applied on top of `config`. domain: the calibration's domain.Domain
    (None: every scan is in it). With preprocess.scale 0 each scan is prepared, and each pair registered, by the
    Registrar at its scale (at_scale; registrar/scale.py); `config` has the lengths of `scale`."""

    def __init__(self, model, config: RegistrarConfig = None, calibrations: dict = None, domain=None, **options):
        config = (config or RegistrarConfig()).with_values(expand_options(options))
        self.settings = config                          # as given: the lengths at scale 1
        self.auto_scale = config.preprocess.scale == 0
        self.scale = config.preprocess.scale or 1.0
        self._at_scale, self._at_scale_lock = {}, threading.Lock()   # prepare_pair asks from two threads
        config = scaled(config, self.scale)
        self.config = config
        # {refine method: Calibration} (registrar/calibration.py); the one for this refinement makes the confidence
        self.calibrations = calibrations or {}
        self.calibration = self.calibrations.get(config.refine.method) or Uncalibrated()
        self.domain = domain
        # the encoder and decoder run on every pair only where the evidence or a gate needs them
        self.network_evidence = (any(f in evidence.NETWORK_FEATURES for f in self.calibration.features)
                                 or config.gates.min_inlier_ratio > 0)
        self.device = resolve_device(config.network.device)
        self.model = at_grid(model, config.network.grid_scale).to(self.device).eval()
        has_fine = getattr(self.model, 'fine', None) is not None
        iterations = config.search.fine_iterations
        if iterations < 0:   # GICP, when it runs, needs no sharper start
            iterations = self.model.cfg.fine_iterations if has_fine and config.refine.method == 'none' else 0
        if iterations > 0 and not has_fine:
            raise UserError(f'fine_iterations {iterations}: needs 0, or weights with a fine matcher')
        self.fine_iterations = iterations
        stages = self.model.cfg.backbone.num_stages
        # the stages these weights have (a smaller network has fewer); none of them is a user error
        self.local_stages = tuple(s for s in config.local.stages if 0 <= s < stages)
        # the hypotheses that solve the local stages' features: their scans keep them
        self.keeps_local = bool({'local', 'overlap'} & set(config.search.hypotheses))
        if self.keeps_local and not self.local_stages:
            raise UserError(f'local.stages {list(config.local.stages)}: these weights have stages 0-{stages - 1}')
        self.score = Scorer(config.scoring.align_radius or 2 * self.model.cfg.backbone.first_voxel)
        self.overlap_radius = 2 * self.model.cfg.backbone.first_voxel   # a point overlaps within this (m)

    @classmethod
    def from_config(cls, config: RegistrarConfig = None, **options) -> 'Registrar':
        """A Registrar with the weights that config.network.weights names ('' : the shipped default)."""
        from ptt_ros.weights import default_weights_path, load_weights
        config = (config or RegistrarConfig()).with_values(expand_options(options))
        weights = config.network.weights or default_weights_path()
        path = calibration_path(weights)
        return cls(load_weights(weights, device='cpu'), config, load_calibrations(path), load_domain(path))

    @classmethod
    def from_pretrained(cls, weights=None, **options) -> 'Registrar':
        """weights: path of a `.pt` with its `.json` card; None = the shipped default in weights/. options: device,
        refine, voxel_size, min_range, max_range, max_points, gicp_resolution, threads, headings,
        fine_iterations (None: the weights' own count without GICP, 0 with it) and the gates' and
        scoring's settings (config.FLAT_NAMES), or 'section.field' names."""
        return cls.from_config(weights='' if weights is None else str(weights), **options)

    def configured(self, **options) -> 'Registrar':
        """A Registrar on the same model with some settings changed."""
        return Registrar(self.model, self.settings, self.calibrations, self.domain, **options)

    def at_scale(self, scale: float) -> 'Registrar':
        """This Registrar with its lengths at `scale` (registrar/scale.py): the same model, calibration and
        domain, built once."""
        if scale == self.scale:
            return self
        with self._at_scale_lock:
            if scale not in self._at_scale:
                self._at_scale[scale] = self.configured(**{'preprocess.scale': scale})
            return self._at_scale[scale]

    # ---- preparation ------------------------------------------------------------------------------------
    def preprocess(self, points) -> np.ndarray:
        """(N, >=3) array -> (K, 3) float32: finite, in range, on the voxel grid, at most max_points."""
        return preprocess(points, self.config.preprocess)

    def defers_network(self) -> bool:
        """Whether prepare() defers a scan's network input to its first use: prior first (search.prior_first, GICP
        and the weights' 'prior' calibration) registers most odometry scans without it."""
        return bool(self.config.search.prior_first and self.config.refine.method == 'gicp'
                    and 'prior' in self.calibrations)

    def prepare(self, points, scale: float = None) -> PreparedScan:
        """points (N, >=3) -> PreparedScan (its network input deferred when defers_network()); ValueError when
        fewer than MIN_POINTS remain. scale: the scale to prepare it at (None: this Registrar's, or with
        preprocess.scale 0 the scan's own: scale.level of its extent on this grid)."""
        if scale is not None and scale != self.scale:
            return self.at_scale(scale).prepare(points)
        started = time.perf_counter()
        xyz = self.preprocess(points)
        own = self.scale if scale is not None else self.scale_of(xyz)
        if own != self.scale:
            return self.at_scale(own).prepare(points)
        if self.defers_network():
            return self.prepare_deferred(xyz, started)
        return self.prepare_preprocessed(xyz, started)

    def scale_of(self, xyz: np.ndarray) -> float:
        """The scale a scan preprocessed here (K, 3) takes: with preprocess.scale 0 scale.level of its extent, else
        this Registrar's."""
        return level(scan_extent(xyz)) if self.auto_scale and len(xyz) else self.scale

    def prepare_pair(self, source, target, network=True):
        """prepare() of both scans at once, on two threads (a scan's pyramid and backbone gain little from a second
        thread); network: build a deferred network input now too (a registration without a prior needs it).
        Returns (source PreparedScan, target PreparedScan)."""
        def prepared(points):
            scan = self.prepare(points)
            if network:
                scan.local   # noqa: B018  (builds a deferred scan's network input here, on this thread)
            return scan
        with ThreadPoolExecutor(2) as pool:
            return tuple(pool.map(prepared, (source, target)))

    def prepare_deferred(self, xyz: np.ndarray, started=None) -> PreparedScan:
        """prepare() from preprocess()'s points (K, 3) with only the first-stage grid now: the pyramid and the
        backbone run when a stage first asks for them."""
        t0 = time.perf_counter() if started is None else started
        _require_points(xyz)
        first = first_grid(xyz, self.model.cfg)

        def network():
            return self.prepare_preprocessed(xyz)
        return PreparedScan.deferred(xyz, first, network, dict(preprocess=(time.perf_counter() - t0) * 1e3),
                                     self.scale)

    def prepare_preprocessed(self, xyz: np.ndarray, started=None) -> PreparedScan:
        """prepare() from preprocess()'s points (K, 3); `started` (perf_counter) is when preprocessing began."""
        scan, timings = self.network_input(xyz, started)
        return self.embed(xyz, scan, timings)

    @torch.no_grad()
    def network_input(self, xyz: np.ndarray, started=None):
        """Preprocessed points (K, 3) -> (model.ScanInput on the device, timings): the pyramid and the tree."""
        t0 = time.perf_counter() if started is None else started
        _require_points(xyz)
        t1 = time.perf_counter()
        scan = prepare_scan(xyz, self.model.cfg, threads=self.config.network.threads).to(self.device)
        return scan, dict(preprocess=(t1 - t0) * 1e3, pyramid=(time.perf_counter() - t1) * 1e3)

    @torch.no_grad()
    def embed(self, xyz: np.ndarray, scan, timings: dict) -> PreparedScan:
        """The backbone on network_input()'s ScanInput -> PreparedScan."""
        t0 = time.perf_counter()
        stages = self.local_stages if self.keeps_local else ()
        feats, first, stage_feats = self.model.embed_stages(scan, stages)
        local = tuple((scan.pyramid.points[s].cpu().numpy(), f.float().cpu().numpy())
                      for s, f in zip(stages, stage_feats)) or None
        return PreparedScan(xyz, scan, feats, dict(timings, backbone=(time.perf_counter() - t0) * 1e3), first,
                            _local=local, scale=self.scale)

    # ---- GICP -------------------------------------------------------------------------------------------
    def gicp_cloud(self, points: np.ndarray, prior: bool = False):
        """Preprocessed source points (N, 3) -> the (small_gicp.PointCloud, KdTree) that PreparedScan.gicp_cloud
        builds for refine_cloud(..., prior) (on the grid of gicp_resolution(prior))."""
        return refine.gicp_cloud(points, self.gicp_resolution(prior), self.config.refine.threads)

    def refine_cloud(self, source_cloud: tuple, target: PreparedScan, initial: np.ndarray, prior: bool = False):
        """GICP of a source given as its gicp_cloud() onto `target` from `initial`: (T (4, 4), inlier ratio).
        prior: `initial` is the caller's prior (refine.prior_distances' rounds, else refine.distances')."""
        if target.scale != self.scale:
            return self.at_scale(target.scale).refine_cloud(source_cloud, target, initial, prior)
        cfg = self.config.refine
        T, ratio, _ = refine.align(source_cloud, target.gicp_cloud(self.gicp_resolution(), cfg.threads), initial,
                                   cfg.threads, cfg.prior_distances if prior else cfg.distances, cfg.max_iterations)
        return T, ratio

    def refine_gicp(self, source: PreparedScan, target: PreparedScan, initial: np.ndarray, prior: bool = False,
                    fine: bool = False):
        """GICP from `initial`, wide then fine (prior: refine_cloud's, the source on gicp_resolution(prior)'s grid
        unless `fine`: a registration's final refinement, which the 'gicp' calibration judges, keeps
        refine.resolution's). Returns (T_target_source (4, 4), inlier ratio of the source)."""
        if target.scale != self.scale:
            return self.at_scale(target.scale).refine_gicp(source, target, initial, prior, fine)
        grid = self.gicp_resolution(prior and not fine)
        return self.refine_cloud(source.gicp_cloud(grid, self.config.refine.threads), target, initial, prior)

    def ready_target(self, target: PreparedScan):
        """PreparedScan.ready_as_target at this Registrar's GICP grid (at the scan's scale): what the next
        registration to `target` from a prior would build first."""
        if target.scale != self.scale:
            return self.at_scale(target.scale).ready_target(target)
        target.ready_as_target(self.gicp_resolution(), self.config.refine.threads)

    def out_of_domain(self, source: PreparedScan, target: PreparedScan) -> str:
        """Why the pair lies outside the calibration's domain (domain.Domain.outside), '' when it does not; each
        scan's extent in the units of its scale."""
        if self.domain is None:
            return ''
        margin = self.config.gates.domain_margin
        return (self.domain.outside(source.extent() / source.scale, margin, 'source', source.coverage())
                or self.domain.outside(target.extent() / target.scale, margin, 'target', target.coverage()))

    def threshold(self, calibration, source: PreparedScan, target: PreparedScan) -> float:
        """The confidence `calibration` accepts the pair's pose at: its threshold, or gates.partial_confidence
        when higher and either scan sees less of the horizon than gates.partial_view (a fitted calibration's
        probability; an uncalibrated structure alignment keeps its own threshold)."""
        gates = self.config.gates
        partial = min(source.coverage(), target.coverage()) < gates.partial_view
        if not partial or isinstance(calibration, Uncalibrated):
            return calibration.threshold
        return max(calibration.threshold, gates.partial_confidence)

    def gicp_resolution(self, prior: bool = False) -> float:
        """GICP's grid (m), at least the voxel grid's: refine.resolution, or with `prior` the source's from the
        caller's prior, refine.prior_resolution (0: refine.resolution). A target is always on refine.resolution's."""
        cfg = self.config.refine
        resolution = cfg.prior_resolution if prior and cfg.prior_resolution > 0 else cfg.resolution
        return max(self.config.preprocess.voxel_size, resolution)

    # ---- registration -----------------------------------------------------------------------------------
    def estimate(self, source: PreparedScan, target: PreparedScan, initial=None, geometric=None, span_deg=360.0):
        """One network pass: estimate.Estimate of the hypothesis that aligns the most structure. geometric,
        optional: the third item of geometric_alignment's answer for the same scans and prior (not solved again).
        span_deg: the yaws the 'bev' hypothesis searches around this start (a heading search's starts share them)."""
        # outside the calibration's domain the result is rejected whatever the encoder finds: no attention there
        attention_below = 0.0 if self.out_of_domain(source, target) else self.config.search.attention_below
        return estimate(self.model, source, target, initial, self.score, self.config.scoring, self.config.local,
                        self.config.search.hypotheses, self.network_evidence, geometric, attention_below,
                        self._bev(source, target, span_deg))

    def _bev(self, source, target, span_deg) -> BevSearch:
        """The 'bev' hypothesis' settings for a pair: none outside the calibration's domain (rejected anyway) and
        none below scale 1: a room is often alike under a half turn, the correlation finds the flip, which can align
        more than the right pose, and the street-fitted calibration trusted such a flip (bench/indoor_sets.py, the
        office os0-128 test drive: accepted at 0.98)."""
        cfg = self.config.search
        below = 0.0 if self.out_of_domain(source, target) or self.scale < 1.0 else cfg.bev_below
        return BevSearch(below, cfg.bev_cell, span_deg, cfg.bev_peaks, self.scale)

    def geometric_alignment(self, source: PreparedScan, target: PreparedScan, initial=None, span_deg=360.0):
        """(the most structure that a hypothesis needing no encoder or decoder (the local solves, the prior,
        'bev' within span_deg) aligns, or None when there is none; the most inliers of a local solve; those
        hypotheses, for estimate()). Ranks the starts of a multi-start search before the network runs on the best."""
        found = geometric_hypotheses(source, target, initial, self.score, self.config.local,
                                     self.config.search.hypotheses, self._bev(source, target, span_deg))
        named, solves = found[0], found[1]
        return (max((alignment for _, alignment, _ in named), default=None),
                max((s.inliers for s in solves if s.transform is not None), default=0), found)

    def register(self, source, target, initial=None, headings=None) -> RegistrationResult:
        """source, target: (N, 3) or (N, 4) float arrays; initial (4, 4), optional: a prior pose. Returns
        T_target_source and its diagnostics. headings: global registration at any relative heading (None: the
        config's search.headings; 0 or 1: one start). Without a prior, a one-start result that the gates reject
        or that is less confident than search.retry_confidence is searched again at the other of
        search.retry_headings headings, and the more confident result kept; below scale 1 (a room) a pair without
        a prior is searched at search.room_headings headings at once. Both scans are prepared from their raw points
        at the finer of their scales."""
        t0 = time.perf_counter()
        headings = self.config.search.headings if headings is None else int(headings)
        search_cfg = self.config.search
        if headings <= 1:
            source_scan, target_scan = self.prepare_pair(source, target, network=initial is None)
            scale = min(source_scan.scale, target_scan.scale)   # both at the finer, from their raw points
            if target_scan.scale != scale:
                target_scan = self.prepare(target, scale=scale)
            if scale < 1.0 and initial is None and search_cfg.room_headings > 1:
                # a room is often alike under a half turn: one start accepted such flips confidently, the search
                # at every heading finds them as rivals; with 4 a pose midway between two starts was missed and
                # its flip accepted (bench/indoor_sets.py --split val)
                result = self.at_scale(scale)._register_headings(
                    np.asarray(source), target_scan, None, search_cfg.room_headings, as_is=source_scan)
                result.timings_ms['total'] = (time.perf_counter() - t0) * 1e3
                return result
            if source_scan.scale != scale:   # after the room search, which grids the raw source itself
                source_scan = self.prepare(source, scale=scale)
            result = self.register_prepared(source_scan, target_scan, initial)
            unsure = not result.success or result.confidence < search_cfg.retry_confidence
            if unsure and initial is None and search_cfg.retry_headings > 1:
                t1 = time.perf_counter()
                retried = self.at_scale(target_scan.scale)._register_headings(
                    np.asarray(source), target_scan, None, search_cfg.retry_headings, skip_first=True)
                if (retried.success, retried.confidence) > (result.success, result.confidence):
                    result = retried
                result.timings_ms['heading_retry'] = (time.perf_counter() - t1) * 1e3
        else:
            points = np.asarray(source)
            if points.ndim != 2 or points.shape[1] < 3:   # before the target, as in one pass
                raise ValueError(f'expected an (N, 3) or (N, 4) array, got shape {points.shape}')
            target_scan = self.prepare(target)
            if self.auto_scale:   # the finer of the two scans' scales
                scale = min(target_scan.scale, self.scale_of(self.preprocess(points)))
                target_scan = target_scan if scale == target_scan.scale else self.prepare(target, scale=scale)
            result = self.at_scale(target_scan.scale)._register_headings(points, target_scan, initial, headings)
        result.timings_ms['total'] = (time.perf_counter() - t0) * 1e3
        return result

    @torch.no_grad()
    def register_prepared(self, source: PreparedScan, target: PreparedScan, initial=None,
                          refined_initial=None, on_network=None) -> RegistrationResult:
        """Registers prepared scans. `initial` (4, 4), optional: a prior pose that competes with the network's
        hypotheses; the network itself needs no guess. refined_initial, optional: refine_cloud()'s (T, inlier
        ratio, ms) of the source from `initial`, computed beforehand; used instead of refining again when the
        prior wins or the chosen pose lies within refine.reuse_m / reuse_deg of its T. The result's
        prior_refinement is that GICP from `initial` wherever it ran (given or computed here). on_network,
        optional: called with no arguments once the prior is not enough and the network's path begins (seconds
        rather than milliseconds). Scans prepared at different scales: the source is prepared again at the
        target's."""
        if target.scale != self.scale:
            return self.at_scale(target.scale).register_prepared(source, target, initial, refined_initial,
                                                                 on_network)
        t0 = time.perf_counter()
        if source.scale != self.scale:
            source, refined_initial = self.prepare(source.points, scale=self.scale), None
        if initial is not None:
            result, refined_initial = try_prior(self, source, target, initial, refined_initial)
            if result is not None:
                result.prior_refinement = refined_initial
                result.timings_ms['total'] = sum(v for k, v in result.timings_ms.items() if k.startswith('source_')) \
                    + (time.perf_counter() - t0) * 1e3
                return result
        if on_network is not None:
            on_network()
        est = self._fine(source, target, self.estimate(source, target, initial))
        result = finish(self, source, target, est, initial is not None, refined_initial)
        result.prior_refinement = refined_initial
        timings = result.timings_ms
        prepared = sum(v for k, v in timings.items() if k.startswith(('source_', 'target_')))
        timings['total'] = prepared + (time.perf_counter() - t0) * 1e3
        return result

    def _fine(self, source, target, est):
        return fine_correction(self.model, source, target, est, self.score, self.fine_iterations,
                               self.config.scoring.fine_tolerance, self.device)

    def register_global(self, source: PreparedScan, target: PreparedScan, headings: int) -> RegistrationResult:
        """Global registration of prepared scans at `headings` relative headings, no prior. The source is the
        start at heading 0 as it is (its network input too, when built); for the other headings its preprocessed
        points are turned and gridded again."""
        if target.scale != self.scale:
            return self.at_scale(target.scale).register_global(source, target, headings)
        t0 = time.perf_counter()
        result = self._register_headings(source.points, target, None, max(int(headings), 2), as_is=source)
        result.timings_ms['total'] = (time.perf_counter() - t0) * 1e3
        return result

    @torch.no_grad()
    def _register_headings(self, points, target_scan, initial, headings, skip_first=False, as_is=None):
        """points (N, >=3) turned to each heading, then prepared; target_scan: a PreparedScan. skip_first: the
        source as it is (heading 0) was solved already. as_is, optional: the PreparedScan of `points` unturned,
        the start at heading 0 when it was prepared at this Registrar's scale."""
        turns = search.heading_starts(headings)[1 if skip_first else 0:]
        if skip_first or (as_is is not None and as_is.scale != self.scale):
            as_is = None
        # turned, then gridded: from the raw cloud where the caller has it (turning a gridded cloud costs accuracy)
        def prepare_turned(M):
            if as_is is not None and M is turns[0]:
                return as_is
            return self.prepare(transform_points(points[:, :3], M), scale=self.scale)
        scan, est, turn, network_ms = search.multi_start(
            self, prepare_turned, target_scan, turns,
            [None if initial is None else initial @ turn.T for turn in turns], self.config.search.retry_below,
            360.0 / headings)
        result = from_start(finish(self, scan, target_scan, self._fine(scan, target_scan, est), initial is not None),
                            turn)
        result.timings_ms.update(headings=float(headings), all_headings=network_ms)
        return result


def _require_points(xyz: np.ndarray):
    """ValueError when fewer than MIN_POINTS preprocessed points (K, 3) remain."""
    if len(xyz) < MIN_POINTS:
        raise ValueError(f'too few points after preprocessing: {len(xyz)} (need {MIN_POINTS})')

# register_node parameters (ros__parameters format), generated from ptt_ros/ros/params.py by
# `python -m ptt_ros.ros.params`; the values are the defaults, `register_node --help` lists them too.
register_node:
  ros__parameters:
    # 'sequence': odometry from input_topic; 'pair': register each source_topic cloud to the target_topic cloud
    # with the nearest stamp
    mode: "sequence"
    # sequence mode: the LiDAR PointCloud2 topic
    input_topic: "/points"
    # pair mode: PointCloud2 topic of the clouds to align
    source_topic: "/source/points"
    # pair mode: PointCloud2 topic of the clouds to align to
    target_topic: "/target/points"
    # pair mode: largest stamp difference (s) between a matched source and target
    max_time_diff: 0.05
    # sequence mode: world frame of the odometry (the first scan, or the scan after ~/reset)
    odom_frame: "odom"
    # sequence mode: child frame of the odometry; '' uses the clouds' frame_id (the pose is the LiDAR's)
    base_frame: ""
    # torch threads for the network, per worker stage (on a small busy machine more threads pay more in
    # hand-offs than they gain)
    threads: 1
    # scans with fewer finite points are skipped (counted as 'too_few_points')
    min_points: 100
    # sequence mode: a scan this far (m) from the keyframe becomes the keyframe; 0 with keyframe_angle 0
    # registers scan to scan
    keyframe_distance: 1.0
    # sequence mode: a scan rotated this much (rad) from the keyframe becomes the keyframe
    keyframe_angle: 0.17453292519943295
    # sequence mode: older keyframes held for a scan that does not register to the last one (tried from the
    # prediction, then globally)
    recovery_keyframes: 4
    # sequence mode: such a scan then tries the network's global mode at this many headings against the newest
    # trusted keyframe, before it falls back (0: off)
    recovery_headings: 4
    # input QoS: 'best_effort' (sensor data, what drivers publish) or 'reliable'
    qos_reliability: "best_effort"
    # input QoS history depth: scans held while the executor is busy (on a loaded machine it can wait over a
    # second; best-effort scans past the depth are lost)
    qos_depth: 50
    # scans waiting for each worker stage, answered in order; when full the oldest waiting one is dropped and
    # counted. 1: the newest scan wins (the freshest pose when the node falls behind)
    queue_size: 1
    # sequence mode: while a scan takes the network's path (after a jump, a relocalisation, a recovery) this
    # many scans wait for each stage instead and are answered in order, late, once it is done; 1: as queue_size
    recovery_queue_size: 10
    # sequence mode: prepare the next scan (preprocessing, backbone) while the current one is registered, so
    # that a scan costs the slower stage, not both
    pipeline: true
    # with pipeline on the CPU: the preparing stage runs in a child process, so the two stages do not share one
    # interpreter lock (false: a second thread); the node then grids half of each scan itself and runs GICP from
    # the prior while the child runs the backbone; not started when prior first defers the backbone to the scans
    # that need it
    prepare_process: true
    # sequence mode: broadcast odom_frame -> base_frame on /tf (needs tf2_msgs); turn off where another node
    # owns that transform
    publish_tf: true
    # seconds between /diagnostics messages
    diagnostics_period: 1.0
    preprocess:
      # voxel grid (m) applied before the network; 0 disables it
      voxel_size: 0.3
      # points nearer than this (m) to the sensor are dropped
      min_range: 0.0
      # points farther than this (m) from the sensor are dropped
      max_range: 100.0
      # cap on points per scan after the voxel grid (random subset, fixed seed)
      max_points: 60000
      # every length setting (grids, radii, noise bounds, GICP distances) times this; 0: chosen from each
      # scan's extent, 1 on street scans (registrar/scale.py)
      scale: 0.0
    network:
      # checkpoint file with its .json card; '' uses the shipped weights/ptt_attention.pt
      weights: ""
      # inference device: 'cpu', 'cuda' (or 'cuda:N'), or 'auto' (cuda when available)
      device: "auto"
      # threads of the backbone pyramid (neighbour search, kernel weights)
      threads: 2
      # the backbone's voxel grids at this multiple of the weights' own (their first voxel, 0.6 m in the
      # shipped weights); the scoring and overlap radii follow
      grid_scale: 0.8
    search:
      # with 'attention' or 'overlap' among the hypotheses: the encoder runs and their poses compete only
      # where the best local solve or prior aligns less structure than this (1: in every estimate)
      attention_below: 0.6
      # with 'bev' among the hypotheses: its poses compete only where the best hypothesis needing no encoder
      # aligns less structure than this (1: in every estimate); never below scale 1 (a room)
      bev_below: 0.6
      # the 'bev' occupancy grid's cell (m)
      bev_cell: 1.0
      # the 'bev' correlation peaks tightened and scored, best first
      bev_peaks: 2
      # global registration: the network also runs on the source turned in 360/headings degree steps, and the
      # pose that aligns the most structure wins (0 or 1: one start)
      headings: 0
      # without a prior, a one-start result the gates reject or less confident than this is searched again at
      # retry_headings headings
      retry_confidence: 0.9
      # headings of that retry, the other starts of a global search (0 or 1: no retry)
      retry_headings: 4
      # below scale 1 (a room) a pair without a prior is searched at this many headings at once, the other
      # headings' poses its rivals (0 or 1: as a street)
      room_headings: 8
      # how many of the best heading starts (ranked by their local solves, or with 'decoder' among the
      # hypotheses by the full estimate) are estimated in full
      retry_starts: 6
      # the next best heading start gets its full estimate while the best aligns under this
      retry_below: 0.6
      # without the decoder among the hypotheses, a multi-start search stops at the first start whose local
      # solve has this many inliers and aligns retry_below (weak solves, 3-10 inliers, can align as much a few
      # degrees off)
      enough_inliers: 20
      # with a prior and GICP (odometry): GICP from the prior first, kept without the network when the
      # weights' 'prior' calibration is confident enough
      prior_first: true
      # iterations of the weights' fine matcher after the estimate; -1: the weights' own count without GICP, 0
      # with it
      fine_iterations: -1
    local:
      # max-clique and solver noise bound (m): matches agree within it
      noise_bound: 1.2
      # stage points nearer than this (m, horizontally) to the sensor are not matched (unless that leaves
      # under half a scan's): the vehicle's own returns and the first ground rings lie alike in every scan and
      # pull the solve to the identity
      min_range: 8.0
      # the robust solver after max-clique pruning: 'gnc' (GNC-TLS, any rotation), 'quatro' (yaw and
      # translation only: both scans level, as on a ground vehicle) or 'both' (each a hypothesis)
      solver: "gnc"
      # fewer mutual matches drop the hypothesis
      min_matches: 10
      # fewer solver inliers drop the hypothesis
      min_inliers: 3
      # coarse to fine: the last of `stages`' superpoint pairs matched best (dual softmax), whose patches'
      # points of the first of `stages` are matched mutually within each pair and solved, one more hypothesis;
      # 0: off
      patch_pairs: 128
      # a patch: the finer stage's points within this (m) of a superpoint
      patch_radius: 3.84
      # the 'overlap' hypothesis: the share of each scan's last-stage superpoints, those the decoder's overlap
      # scores rank highest, that it matches
      overlap_share: 0.5
      # with patch_pairs, the first of `stages` is matched inside the patches only, not over the whole scans
      # as well
      patches_only: false
    refine:
      # refinement after the network: 'gicp' (small_gicp) or 'none'
      method: "gicp"
      # GICP's voxel grid (m), at least preprocess.voxel_size (coarser is faster)
      resolution: 0.5
      # GICP's grid (m) of the source aligned from the caller's prior (the odometry's guess), at least
      # preprocess.voxel_size; 0: refine.resolution. The target keeps refine.resolution's grid
      prior_resolution: 0.75
      # threads of GICP
      threads: 2
      # GICP iterations per round
      max_iterations: 30
      # a pose this close (m) to a GICP result computed beforehand reuses it (GICP gathers correspondences
      # within the first round distance)
      reuse_m: 1.0
      # the same in degrees
      reuse_deg: 2.0
    scoring:
      # a source structure point aligns within this (m) of the target; 0: twice the first backbone voxel
      align_radius: 0.0
      # decoder correspondences within this (m) of the pose are inliers; 0: the superpoint voxel
      inlier_radius: 0.0
      # the fine matcher's correction is kept unless it aligns this much less (a sharper pose moves points
      # across the radius either way)
      fine_tolerance: 0.03
      # the pose shifted this far (m) both ways along the target's weakest horizontal direction counts among
      # its rivals (the margin evidence): a pose that aligns as well a few metres along a road is not pinned
      # along it; 0: off
      weak_probe: 2.5
    landmarks:
      # a degenerate target's shift is settled when this many landmark points agree
      min_points: 6
      # and this many times as many as on any shift `apart` m away
      ratio: 2.5
      # shifts (m) searched along the weak direction, either way
      span: 30.0
      # shift step (m)
      step: 0.25
      # a rival shift lies this far (m) from the best; less travel tells nothing
      apart: 1.5
      # a source landmark agrees within this (m) of a target landmark
      tolerance: 0.5
    gates:
      # confidence a pose needs to succeed; 0: the threshold chosen with the weights' calibration (without
      # one: 0.25 of structure alignment)
      min_confidence: 0.0
      # share of overlap-weighted decoder correspondences that must agree (0: not gated; above 0 the encoder
      # and decoder run on every pair)
      min_inlier_ratio: 0.0
      # share of source points GICP must pair
      min_gicp_inlier_ratio: 0.3
      # target's horizontal observability below this: degenerate (a corridor)
      min_observability: 0.03
      # a scan whose median horizontal range after preprocessing (in its scale's units) or share of the
      # horizon is under the smallest of the calibration's scans divided by this is rejected (out_of_domain);
      # 0: never
      domain_margin: 3.0
      # a pose that aligns less than this more structure than its best rival (a hypothesis or weak probe at
      # least 2 m / 5 deg away: the 'margin' evidence) is ambiguous and rejected (at scale 1, street scans,
      # and not in a corridor, which the degenerate gate handles); 0: off
      min_margin: 0.075
      # a pair where a scan sees less of the horizon than this (domain.scan_coverage: 0.98-1.0 on most street
      # scans, 0.76-0.99 on the 128-beam drive's) is a partial view
      partial_view: 0.9
      # the least confidence a partial view's pose is accepted at (above the calibration's threshold: a wrong
      # pose of a partial view keeps more of its evidence than a whole view's); 0: the calibration's threshold
      partial_confidence: 0.85

# register_node parameters (ros__parameters format): `ros2 run ptt_ros register_node --ros-args --params-file
# <share>/ptt_ros/config/register_node.yaml`. Values here are the defaults; `register_node --help` lists them too.
register_node:
  ros__parameters:
    # 'sequence': odometry from input_topic; 'pair': register each source_topic cloud to the target_topic cloud with
    # the nearest stamp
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
    # checkpoint file; '' uses the shipped default in share/ptt_ros/weights
    weights: ""
    # inference device: 'cpu', 'cuda' (or 'cuda:N'), or 'auto' (cuda when available)
    device: "auto"
    # refinement after the network: 'gicp' (small_gicp) or 'none'
    refine: "gicp"
    # voxel grid size (m) applied before the network
    voxel_size: 0.3
    # voxel grid (m) of the GICP refinement, at least voxel_size (coarser is faster)
    gicp_resolution: 0.5
    # torch threads for the network, per worker stage (on 2 busy cores, 2 threads made the node slower: its small
    # operations pay more in thread hand-offs than they gain)
    threads: 1
    # threads of GICP (small_gicp) and of the backbone pyramid (neighbour search, kernel weights); measured on 2
    # cores, 2 instead of 1 thread: GICP 13 -> 7 ms, pyramid 25.5 -> 15 ms a simulated 117k-point HDL-64E scan
    gicp_threads: 2
    # pair mode: for clouds at any relative heading, also run the network on the source turned in 360/headings
    # degree steps and keep the best pose (costs that many passes; 0: one pass)
    headings: 0
    # network passes per registration, each on the source moved by the previous estimate (kept when it aligns more
    # structure)
    passes: 1
    # iterations of the weights' fine matcher after the passes (point-level matching below the superpoints); -1: the
    # weights' own count with refine 'none', 0 with 'gicp'
    fine_iterations: -1
    # when the estimate aligns little structure, start the network again from 26 offsets (up to 12 m and 20 deg)
    # around the prior and keep the best pose (costs seconds a scan on 2 cores, so off for real-time odometry)
    restarts: false
    # points nearer than this (m) to the sensor are dropped
    min_range: 0.0
    # points farther than this (m) from the sensor are dropped
    max_range: 100.0
    # cap on points per scan after the voxel grid (random subset, fixed seed)
    max_points: 60000
    # scans with fewer finite points are skipped (counted as 'too_few_points')
    min_points: 100
    # sequence mode: a scan this far (m) from the keyframe becomes the keyframe; 0 with keyframe_angle 0 registers
    # scan to scan
    keyframe_distance: 1.0
    # sequence mode: a scan rotated this much (rad) from the keyframe becomes the keyframe
    keyframe_angle: 0.1745
    # input QoS: 'best_effort' (sensor data, what drivers publish) or 'reliable'
    qos_reliability: "best_effort"
    # input QoS history depth
    qos_depth: 10
    # scans waiting for each worker stage; when full the oldest waiting one is dropped and counted (1: the newest
    # scan wins)
    queue_size: 1
    # sequence mode: prepare the next scan (preprocessing, backbone) while the current one is registered, so that a
    # scan costs the slower stage, not both
    pipeline: true
    # with pipeline on the CPU: the preparing stage runs in a child process, so the two stages do not share one
    # interpreter lock (false: a second thread). The node then grids half of each scan itself and runs GICP from
    # the prior while the child runs the backbone
    prepare_process: true
    # sequence mode: broadcast odom_frame -> base_frame on /tf (needs tf2_msgs); turn off where another node owns
    # that transform
    publish_tf: true
    # seconds between /diagnostics messages
    diagnostics_period: 1.0

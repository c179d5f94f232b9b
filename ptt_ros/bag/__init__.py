"""Bags via `rosbags`: writer (staged, MCAP/sqlite3), reader (rosbag2 + ROS 1), PointCloud2/pose messages,
the KITTI -> bag converter (from_kitti) and the DDS player (player; imports rclpy only when playing)."""

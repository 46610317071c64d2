"""Recorded ROS 2 data in and out: rosbag2 bags (sqlite3 or mcap storage) and MCAP exports.

``reader`` opens a bag and yields its messages by topic role (odometry, cmd_vel, cameras,
lidar, markers, tracks) with the topic names of robot.toml; ``replay`` runs them through the
same perception pipeline the robot uses, in log-time order; ``split`` cuts the result into
trials; ``record`` writes an emulated trial as a bag (for tests and demos); ``mcap_export``
writes a trial's arrays as ROS 2 messages in one MCAP file for Foxglove and ``ros2 bag play``.
"""

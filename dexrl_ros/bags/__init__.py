"""Episode bags: writing (one rosbag2/MCAP bag per episode, crash-safe), reading (MCAP, sqlite3,
truncated files), transition extraction for learning, bag info and plots. No rclpy here."""

"""Trial logs: ``mcaplog`` writes and validates the MCAP trial logs (rosbag2 layout),
``replay`` republishes one with its timing, ``render`` draws one (GIF/MP4)."""

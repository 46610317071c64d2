"""The real robot over eclipse-zenoh: the link, its session and its latency (real-time
scheduling, which the simulated link uses too, is robot_link/realtime.py)."""

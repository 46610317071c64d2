"""The real robot over eclipse-zenoh: the link, its session, latency and real-time scheduling."""

"""The 50 Hz control loop: its thread, tick records, timing, trial phases and link status."""

"""The Lab service: the store, the robot link and the control loop behind one set of operations."""

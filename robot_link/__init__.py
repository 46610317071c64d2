"""Robot and sensors behind one interface (see ``robot_link.base.RobotLink``)."""

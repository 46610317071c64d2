"""ROS 2 messages as CDR bytes (via rosbags): the types pedsafe speaks and their codecs."""

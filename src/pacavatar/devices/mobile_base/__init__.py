"""Mobile base: the iRobot Create 2."""

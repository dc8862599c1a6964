"""The prescribed motion of the frame tree and the loads the panels put on it."""

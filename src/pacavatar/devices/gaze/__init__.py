"""Gaze sources: Tobii trackers, network gaze streams, the simulated patient, the mouse."""

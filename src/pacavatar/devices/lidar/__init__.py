"""2-D laser scanner: the YDLIDAR G4."""

"""The avatar's camera."""

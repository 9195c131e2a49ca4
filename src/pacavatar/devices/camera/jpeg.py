"""JPEG encoding shared by the cameras (simplejpeg, libjpeg-turbo)."""

from __future__ import annotations

import numpy as np
import simplejpeg

__all__ = ["JPEG_SUBSAMPLINGS", "check_jpeg_settings", "encode_rgb_jpeg"]

JPEG_SUBSAMPLINGS = ("444", "422", "420", "440", "411")


def check_jpeg_settings(quality: int, subsampling: str) -> None:
    """Refuse JPEG settings simplejpeg would refuse later, at construction."""
    if not 1 <= quality <= 100:
        raise ValueError("jpeg_quality must be in 1..100")
    if subsampling not in JPEG_SUBSAMPLINGS:
        raise ValueError(f"jpeg_subsampling must be one of {', '.join(JPEG_SUBSAMPLINGS)}")


def encode_rgb_jpeg(rgb: np.ndarray, quality: int, subsampling: str = "444", colorspace: str = "RGB") -> bytes:
    """JPEG bytes of an (h, w, 3) uint8 image in ``colorspace`` order (RGB or BGR)."""
    return simplejpeg.encode_jpeg(np.ascontiguousarray(rgb), quality, colorspace, subsampling)

"""Versions of the numerical components, recorded in every result document."""
from __future__ import annotations

from importlib import metadata


def versions() -> dict[str, str]:
    """{"mrcal", "opencv", "numpy", "calsvc"} -> version strings."""
    import cv2
    import numpy as np

    def dist(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "unknown"

    return {
        "mrcal": dist("mrcal"),
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "calsvc": dist("calsvc"),
    }

"""The region of interest, as calib.quality uses it (defined in calib.roi, a
leaf module that calib.config can import without a cycle)."""
from calib.roi import (
    Roi,
    RoiCircle,
    RoiFull,
    RoiPolygon,
    RoiRect,
    check_roi_fits,
    describe_roi,
    parse_roi_spelling,
    roi_dict,
    roi_mask,
)

__all__ = ["Roi", "RoiCircle", "RoiFull", "RoiPolygon", "RoiRect", "check_roi_fits", "describe_roi",
           "parse_roi_spelling", "roi_dict", "roi_mask"]

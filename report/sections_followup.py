"""Moved to report.sections.derived (the sections of follow-up jobs); kept
so existing imports keep working."""
from report.sections.derived import (
    config_changes,
    projection_diff_map,
    rerun_link_section,
    rerun_section,
    selfcal_section,
    standalone_page,
    stereo_errors_section,
)

__all__ = ["config_changes", "projection_diff_map", "rerun_link_section", "rerun_section", "selfcal_section",
           "standalone_page", "stereo_errors_section"]

"""What every report section shares: the Jinja2 environment over report/templates, number
formatting (the ``fmt`` filter) and ``render_section`` for extra sections."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from jinja2 import Environment, FileSystemLoader, select_autoescape
from markupsafe import Markup

TEMPLATES = Path(__file__).resolve().parent.parent / "templates"


ENV = Environment(
    loader=FileSystemLoader(str(TEMPLATES)),
    autoescape=select_autoescape(["html"]),
    trim_blocks=True,
    lstrip_blocks=True,
)


def format_value(v: Any, digits: int = 4) -> str:
    """A number, flag or text as the report shows it ("-" for None)."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):  # never "nan" / "inf" on a page a person reads
            return "-"
        return f"{float(v):.{digits}g}" if abs(v) >= 1e-3 or v == 0 else f"{float(v):.3e}"
    return str(v)


ENV.filters["fmt"] = format_value


def render_section(title: str, html_body: str) -> str:
    """One report section (a card with a heading) around trusted HTML.

    html_body is inserted as is (the caller escapes any user text in it,
    e.g. with markupsafe.escape); figures in it must be data URIs.
    Returns the section's HTML, to pass to ``render_report(extra_sections=)``.
    """
    return ENV.get_template("section.html").render(title=title, body=Markup(html_body))


def num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) \
        and np.isfinite(v) else None

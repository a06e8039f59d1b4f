"""Every service setting is documented in the README's settings table."""
from __future__ import annotations

from pathlib import Path

from service.settings import Settings

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()


def test_every_setting_is_in_the_readme() -> None:
    missing = [f"CALSVC_{n.upper()}" for n in Settings.model_fields if f"`CALSVC_{n.upper()}`" not in README]
    assert not missing, f"settings missing from README.md: {missing}"


def test_every_setting_has_a_description() -> None:
    assert all(f.description for f in Settings.model_fields.values())

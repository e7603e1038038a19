"""The HTML pages the host writes (the demo's report, a campaign's), as Jinja2 templates
beside this module: every value escaped (autoescape), a missing one an error."""

from __future__ import annotations

from functools import cache
from pathlib import Path


@cache
def _env():
    import jinja2

    return jinja2.Environment(loader=jinja2.FileSystemLoader(Path(__file__).parent),
                              autoescape=True, undefined=jinja2.StrictUndefined,
                              trim_blocks=True, lstrip_blocks=True)


def render(template: str, **values) -> str:
    """The template file ``template`` (here) filled with ``values``."""
    return _env().get_template(template).render(**values)

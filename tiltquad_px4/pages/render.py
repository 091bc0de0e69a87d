"""Render a page: one Jinja2 template set, Bokeh's JavaScript inlined (no network needed)."""

from __future__ import annotations

import functools
import html
from typing import Any

from tiltquad_px4.formatting import format_value, kind_of

__all__ = ["fmt", "preload", "render_page"]


def fmt(v: Any, title: str = "") -> str:
    """A table cell through the one number formatter, as the quantity its column's title
    names (:func:`tiltquad_px4.formatting.kind_of`)."""
    return format_value(v, kind_of(title))


@functools.lru_cache(maxsize=1)
def _environment() -> Any:
    import jinja2

    env = jinja2.Environment(loader=jinja2.PackageLoader("tiltquad_px4.pages", "templates"),
                             autoescape=True, trim_blocks=True, lstrip_blocks=True,
                             undefined=jinja2.StrictUndefined)
    env.filters["num"] = fmt
    return env


@functools.lru_cache(maxsize=1)
def _bokeh_js() -> str:
    """BokehJS inlined: the core bundle and the plotting API the figure script uses, read
    from Bokeh's package as ``bokeh.resources.Resources(mode="inline")`` writes them (without
    importing Bokeh: a third of a log report's start-up)."""
    import importlib.util
    from pathlib import Path

    js = Path(importlib.util.find_spec("bokeh").origin).parent / "server" / "static" / "js"
    return "".join(f"<script>\n/* BEGIN {n} */\n{(js / n).read_text('utf-8')}\n/* END {n} */"
                   "\n</script>\n" for n in ("bokeh.min.js", "bokeh-api.min.js")) \
        + '<script>\nBokeh.set_log_level("info");\n</script>\n'


@functools.lru_cache(maxsize=1)
def _figures_js() -> str:
    """The script drawing the figure specifications (``templates/figures.js``)."""
    from importlib.resources import files

    return files("tiltquad_px4.pages").joinpath("templates", "figures.js").read_text("utf-8")


def preload() -> None:
    """Load the templates and BokehJS now (e.g. before forking workers that share them)."""
    _environment()
    _bokeh_js()
    _figures_js()


def render_page(template: str, context: dict[str, Any]) -> str:
    """The HTML text of ``template`` filled with ``context``.

    ``context["figures"]`` (optional) maps names to :class:`~.figures.Figure`; the template
    places each by name with ``{{ plots[name] }}``. Their specifications go into the page as
    JSON, with BokehJS and the script that draws them inlined: the page loads from
    ``file://`` with no network.
    """
    from markupsafe import Markup

    figures = context.get("figures") or {}
    ctx = dict(context, plots={}, bokeh_js=Markup(""), bokeh_script=Markup(""))
    if figures:
        import orjson

        data = orjson.dumps({k: f.to_json() for k, f in figures.items()}).decode()
        data = data.replace("</", "<\\/")
        divs = {k: Markup(f'<div data-figure="{html.escape(k)}"></div>') for k in figures}
        ctx.update(plots=divs,
                   bokeh_js=Markup(_bokeh_js()),
                   bokeh_script=Markup(f'<script type="application/json" id="tiltquad-figures">'
                                       f'{data}</script>\n<script>{_figures_js()}</script>'))
    return _environment().get_template(template).render(**ctx)

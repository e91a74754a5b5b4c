"""The landing page at ``/``: the 3D page's address and every term's parameters, from
``app/static/index.html``; its stylesheet and the rest of ``app/static`` are served at ``/static``."""

from __future__ import annotations

import html
import importlib.resources

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from app.api.context import Context
from solver.terms import TERM_CLASSES

STATIC = importlib.resources.files("app") / "static"  # inside the package, so a wheel carries it
router = APIRouter()


def landing_page(viewer_url: str | None) -> str:
    """``app/static/index.html`` with the viewer's address and every term's parameter docs filled in."""
    sections = []
    for term_class in TERM_CLASSES:
        rows = "".join(
            f"<tr><td><code>{p.name}</code></td><td>{html.escape(p.doc)}</td><td><code>{p.default}</code></td></tr>"
            for p in term_class.parameters
        )
        key = term_class.section or "(top level)"
        sections.append(
            f"<h3><code>{key}</code></h3><p>{html.escape(term_class.doc)}</p>"
            f"<table><tr><th>key</th><th>what it does</th><th>default</th></tr>{rows}</table>"
        )
    viewer = (
        f'<a href="{viewer_url}">the 3D tuning page</a>'
        if viewer_url
        else "the 3D tuning page (not running: started with --headless)"
    )
    page = (STATIC / "index.html").read_text()
    return page.replace("{{viewer}}", viewer).replace("{{terms}}", "\n".join(sections))


@router.get("/", include_in_schema=False)
def landing(context: Context) -> HTMLResponse:
    return HTMLResponse(landing_page(context.viewer_url))

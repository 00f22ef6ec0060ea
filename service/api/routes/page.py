"""``/``: the web page (service.web)."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

router = APIRouter(include_in_schema=False)


@router.get("/", response_class=HTMLResponse)
def index() -> str:
    from service.web import INDEX_HTML
    return INDEX_HTML

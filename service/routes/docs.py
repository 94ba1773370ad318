"""``/docs``: FastAPI's interactive API page (Swagger UI), served from this app's own files.

FastAPI's built-in page loads Swagger UI from a CDN; this service makes no third-party requests,
so the page here loads the ``swagger-ui-dist`` files that set-up unpacked into the vendor folder
(``scripts/fetch_swagger_ui.sh``) and the schema from ``/openapi.json``. Without those files the
page answers 503 with the command that installs them.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse

from service.errors import ApiError, ErrorBody

router = APIRouter(tags=["docs"])
#: Swagger UI's files, relative to the vendor folder and to its URL ``/static/vendor``.
SWAGGER_DIR = Path("swagger-ui")
SWAGGER_FILES = ("swagger-ui-bundle.js", "swagger-ui.css", "favicon-32x32.png")
VENDOR_URL = "/static/vendor"


@router.get("/docs", operation_id="getDocs", response_class=HTMLResponse, include_in_schema=False,
            summary="Interactive API page",
            responses={200: {"content": {"text/html": {}}, "description": "Swagger UI"},
                       503: {"model": ErrorBody, "description": "Swagger UI is not installed"}})
def docs(request: Request) -> HTMLResponse:
    """Every route of this API, to read and try from the browser (Swagger UI)."""
    vendor = request.app.state.settings.vendor_dir / SWAGGER_DIR
    if not all((vendor / name).is_file() for name in SWAGGER_FILES):
        raise ApiError(503, "docs_unavailable", "Swagger UI is not installed on the server: run "
                       "`bash scripts/fetch_swagger_ui.sh` (part of `bash scripts/setup.sh`)")
    base = f"{VENDOR_URL}/{SWAGGER_DIR}"
    return get_swagger_ui_html(
        openapi_url=request.app.openapi_url, title=f"{request.app.title}: API",
        swagger_js_url=f"{base}/swagger-ui-bundle.js", swagger_css_url=f"{base}/swagger-ui.css",
        swagger_favicon_url=f"{base}/favicon-32x32.png",
        swagger_ui_parameters={"validatorUrl": None},  # no badge from validator.swagger.io
    )

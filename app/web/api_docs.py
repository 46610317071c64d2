"""The API docs page (``/docs``) from packaged files: Swagger UI's script and style come from
the ``swagger-ui-py`` package (Swagger UI 5, which reads FastAPI's OpenAPI 3.1; the
``swagger-ui-bundle`` package's 4.15 cannot) and are served at ``/docs/assets``, not from a
CDN, as the robot's LAN has no internet (FastAPI's default page stayed blank there). ReDoc
has no packaged copy, so it is off; the OpenAPI schema itself stays at ``/openapi.json``.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from swagger_ui.utils import SWAGGER_UI_PY_ROOT

ASSETS = "/docs/assets"


def add_api_docs(app: FastAPI) -> None:
    """Serve ``/docs`` (Swagger UI) from the package's files; ``app`` made with ``docs_url=None``."""
    app.mount(ASSETS, StaticFiles(directory=SWAGGER_UI_PY_ROOT / "static"), name="docs-assets")

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        return get_swagger_ui_html(openapi_url=app.openapi_url or "/openapi.json", title=f"{app.title} — API",
                                   swagger_js_url=f"{ASSETS}/swagger-ui-bundle.js",
                                   swagger_css_url=f"{ASSETS}/swagger-ui.css",
                                   swagger_favicon_url=f"{ASSETS}/favicon-32x32.png")

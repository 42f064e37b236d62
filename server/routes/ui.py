"""``GET /``: the operator UI from ``web_dir`` (``index.html``; ``login.html`` or a built-in form
when a login is needed) and its assets under ``/static/`` (public: code, no data)."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, FastAPI
from fastapi.responses import FileResponse, HTMLResponse, Response
from fastapi.staticfiles import StaticFiles

from server.auth import Role, allows
from server.deps import RoleDep, SettingsDep

NOT_INSTALLED_HTML = (
    "<!doctype html><title>TAM ground station</title>"
    "<p>TAM ground station: the operator UI is not installed (no web/ folder).</p>"
)
LOGIN_HTML = """<!doctype html><title>TAM ground station: login</title>
<form id="f"><input type="password" id="p" placeholder="password" autofocus>
<button>Log in</button> <span id="e"></span></form>
<script>
document.getElementById("f").onsubmit = async (ev) => {
  ev.preventDefault();
  const r = await fetch("/api/login", {method: "POST", headers: {"Content-Type":
    "application/json"}, body: JSON.stringify({password: document.getElementById("p").value})});
  if (r.ok) location.reload(); else document.getElementById("e").textContent = "wrong password";
};
</script>"""

router = APIRouter()


@router.get("/", include_in_schema=False)
async def index(settings: SettingsDep, role: RoleDep) -> Response:
    web_dir: Path = settings.web_dir
    if not allows(role, Role.VIEWER):
        login_page = web_dir / "login.html"
        if login_page.is_file():
            return FileResponse(login_page)
        return HTMLResponse(LOGIN_HTML)
    page = web_dir / "index.html"
    if page.is_file():
        return FileResponse(page)
    return HTMLResponse(NOT_INSTALLED_HTML)


def mount_static(app: FastAPI, web_dir: Path) -> None:
    """Serve ``web_dir/static`` under ``/static/`` if it exists."""
    static_dir = web_dir / "static"
    if static_dir.is_dir():
        app.mount("/static", StaticFiles(directory=static_dir), name="static")

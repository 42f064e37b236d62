"""The operator page in a real browser: drone online, pose moving, 3D view rendering.

Needs Debian's chromium at /usr/bin/chromium (``apt-get install -y chromium``; CI installs it)
and the ``playwright`` Python package (its own browser downloads are never used).
"""

from __future__ import annotations

import time
from pathlib import Path

from playwright.sync_api import Page, expect

from tests.e2e.conftest import DRONE_ID, FakeDrone, LiveServer

UI_TIMEOUT_MS = 15_000
VISER_CLIENT_TIMEOUT_S = 20.0


def test_page_shows_live_drone_and_3d_view(
    page: Page, live_server: LiveServer, fake_drone: FakeDrone, tmp_path: Path
) -> None:
    page.goto(live_server.base_url + "/")
    card = page.locator(f'article.drone[data-drone="{DRONE_ID}"]')
    expect(card.locator(".online-state")).to_have_text("online", timeout=UI_TIMEOUT_MS)
    expect(page.locator("#server-link")).to_have_text("server connected")

    position = card.locator(".position")
    expect(position).to_contain_text("x ", timeout=UI_TIMEOUT_MS)
    first = position.inner_text()
    expect(position).not_to_have_text(first, timeout=UI_TIMEOUT_MS)

    # The status keys the agent publishes light the panel; odometry reports a degenerate
    # direction (amber), the rest is nominal.
    for light, colour in (("laser", "green"), ("servo", "green"), ("FC", "green")):
        expect(card.locator(f'tr[data-light="{light}"] .light-{colour}')).to_have_count(
            1, timeout=UI_TIMEOUT_MS
        )
    expect(card.locator('tr[data-light="odometry"] .light-amber')).to_have_count(1)
    # Link: green within 1 s of the last message, amber to 2 s (a browser starved of CPU, as
    # in a one-core CI run, shows amber); never red or grey while the drone publishes.
    link = card.locator('tr[data-light="link"]')
    try:
        expect(link.locator(".light-red")).to_have_count(0)
        expect(link.locator(".light-grey")).to_have_count(0)
    except AssertionError as exc:  # seen once in CI: say what the page and the server saw
        drones = page.request.get(live_server.base_url + "/api/drones").json()
        raise AssertionError(
            f"link light {link.inner_text()!r} at {time.time():.3f}; server: {drones}"
        ) from exc

    # The 3D view: viser's client inside the iframe, connected through the /viser proxy.
    canvas = page.frame_locator("#viser").locator("canvas").first
    expect(canvas).to_be_visible(timeout=UI_TIMEOUT_MS)
    box = canvas.bounding_box()
    assert box is not None and box["width"] > 100 and box["height"] > 100
    scene = live_server.app.state.viz_scene
    deadline = time.monotonic() + VISER_CLIENT_TIMEOUT_S
    while not scene.server.get_clients():
        assert time.monotonic() < deadline, "viser client never connected through /viser"
        page.wait_for_timeout(100)
    assert DRONE_ID in scene.drone_ids

    frame = page.frame_locator("#viser")
    expect(frame.get_by_text("WebGL unavailable")).to_have_count(0)
    # Headless chromium renders in software; viser says so in a notice, closed for the picture.
    notice = frame.locator(".mantine-Notification-root", has_text="Software WebGL")
    if notice.count():
        notice.locator("button").first.click()
    page.wait_for_timeout(2000)  # let the scene draw the drone and the sweep for the picture
    shot = tmp_path / "ui.png"  # the README's picture: scripts/readme_pictures.py
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 10_000


def test_banner_when_drone_link_drops(
    page: Page, live_server: LiveServer, fake_drone: FakeDrone
) -> None:
    page.goto(live_server.base_url + "/")
    card = page.locator(f'article.drone[data-drone="{DRONE_ID}"]')
    expect(card.locator(".online-state")).to_have_text("online", timeout=UI_TIMEOUT_MS)
    banner = page.locator("#banner")
    expect(banner).to_be_hidden()
    fake_drone.close()
    expect(card.locator(".online-state")).to_have_text("offline", timeout=UI_TIMEOUT_MS)
    expect(banner).to_be_visible()
    expect(banner).to_contain_text(f"Link to drone {DRONE_ID} lost")

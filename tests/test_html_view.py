"""The interactive HTML view: self-contained, and drawn by a real browser without errors.

The browser tests run Debian's Chromium headless (planner/io/headless_browser.py), installing
it with apt-get where it is missing (as root, as CI runs); they are skipped, with the reason,
only where it cannot be installed. The network is cut off in the browser, so any remote resource
the page asked for would show up as a failed load.
"""

from __future__ import annotations

import io
from html.parser import HTMLParser

import numpy as np
import pytest

from planner.config import VesselSpec
from planner.geometry.rbc import Cells
from planner.geometry.world import World
from planner.io import headless_browser as browser
from planner.io.html_view import DIV_ID, build_view, cells_near, write_html_view

READY = f"document.querySelector('#{DIV_ID} .gl-container canvas') !== null"


@pytest.fixture(scope="session")
def chromium() -> str:
    exe, why = browser.find_chromium(install=True)
    if exe is None:
        pytest.skip(f"no headless browser for the HTML view tests: {why}")
    return exe


@pytest.fixture(scope="module")
def scene():
    """A short straight vessel, three cells beside the route and one far off, a helix."""
    centers = np.array([[0.0, 5.0, 12.0], [-4.0, -3.0, 22.0], [3.0, 0.0, 34.0], [0.0, 0.0, 300.0]])
    axes = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.6, 0.8], [0.0, 0.0, 1.0]])
    world = World.build(VesselSpec("straight", radius=10, length=50),
                        Cells(centers, axes, np.full(4, 1.5)))
    t = np.linspace(0.0, 1.0, 81)
    traj = np.column_stack([3 * np.sin(6 * t), 3 * np.cos(6 * t) - 3, 2 + 46 * t])
    path = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 25.0], [0.0, 0.0, 48.0]])
    return world, path, traj, t


def _write(tmp_path, scene, name="view.html", **kw):
    world, path, traj, t = scene
    page = tmp_path / name
    write_html_view(page, world, path, traj, t, traj[0], path[-1], **kw)
    return page


class _Resources(HTMLParser):
    """Every src/href attribute of the page's tags (script bodies are not parsed as tags)."""

    def __init__(self):
        super().__init__()
        self.links: list[tuple[str, str]] = []

    def handle_starttag(self, tag, attrs):
        self.links += [(tag, v) for k, v in attrs if k in ("src", "href") and v]


def test_page_is_self_contained_and_reproducible(tmp_path, scene):
    page = _write(tmp_path, scene, title="run <b>[red]</b> & co")
    text = page.read_text()
    parser = _Resources()
    parser.feed(text)
    assert parser.links == []  # no <script src>, <link href>, <img src>: plotly.js is inlined
    assert "Plotly.newPlot" in text and len(text) > 1_000_000
    # The title is shown literally: escaped for plotly's HTML-like text.
    assert "run &lt;b&gt;[red]&lt;\\u002fb&gt; &amp; co" in text
    again = _write(tmp_path / "again", scene, title="run <b>[red]</b> & co")
    assert again.read_bytes() == page.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again", "view.html"]
    assert not list(tmp_path.glob(".*"))  # the atomic write left no temporary file


def test_only_cells_near_the_route_are_drawn(scene):
    world, path, traj, t = scene
    route = np.concatenate([traj, path])
    assert list(cells_near(world.cells.centers, route, 14.0)) == [0, 1, 2]
    fig = build_view(world, path, traj, t, traj[0], path[-1])
    cells = [tr for tr in fig.data if tr.name and tr.name.startswith("cells near")]
    assert len(cells) == 1 and cells[0].name.endswith("(3)")
    # A static world: the slider moves only the robot marker.
    assert fig.frames and all(len(f.data) == 1 for f in fig.frames)


def test_view_checks_its_arrays(scene):
    world, path, traj, t = scene
    with pytest.raises(ValueError, match="times"):
        build_view(world, path, traj, t[:-1], traj[0], path[-1])
    with pytest.raises(ValueError, match="cells_over_time"):
        build_view(world, path, traj, t, traj[0], path[-1],
                   cells_over_time=np.zeros((len(t), 2, 3)))


def test_cells_that_never_move_are_drawn_once(scene):
    world, path, traj, t = scene
    still = np.broadcast_to(world.cells.centers, (len(t), len(world.cells), 3))
    fig = build_view(world, path, traj, t, traj[0], path[-1], cells_over_time=still)
    assert all(len(f.data) == 1 for f in fig.frames)


def test_page_loads_and_draws_in_chromium(tmp_path, scene, chromium):
    page = _write(tmp_path, scene, title="straight R 10 test")
    report = browser.load_page(chromium, page, 1000, 650, ready_js=READY)
    assert report.ready, f"the 3D scene was never drawn: {report.messages}"
    assert report.errors == []
    # plotly reports a bad figure with console.trace("WARN: ...") rather than an error.
    assert [m for m in report.messages if m.startswith("console.trace")] == []
    colours, spread = browser.pixel_spread(report.screenshot)
    assert colours > 200 and spread > 5.0, (colours, spread)
    # The middle of the page, where the WebGL scene is, is not blank either.
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(report.screenshot)).convert("RGB"))
    h, w, _ = img.shape
    middle = img[h // 4: 3 * h // 4, w // 4: 3 * w // 4].reshape(-1, 3)
    assert len(np.unique(middle, axis=0)) > 100
    # The cells' red is there (a WebGL drawing, not only the page's text and slider).
    red = (middle[:, 0] > 100) & (middle[:, 1] < 60) & (middle[:, 2] < 70)
    assert red.mean() > 0.002


def test_moving_cells_are_animated_in_chromium(tmp_path, scene, chromium):
    world, path, traj, t = scene
    drift = np.zeros((len(t), len(world.cells), 3))
    drift[:, :, 2] = 4.0 * t[:, None]  # every cell drifts 4 a down the vessel
    page = _write(tmp_path, scene, cells_over_time=world.cells.centers + drift)
    fig = build_view(world, path, traj, t, traj[0], path[-1],
                     cells_over_time=world.cells.centers + drift)
    assert all(len(f.data) == 2 for f in fig.frames)  # the robot and the cells
    probe = f"""(async () => {{
        const gd = document.getElementById('{DIV_ID}');
        const k = gd.data.findIndex(tr => (tr.name || '').startsWith('cells near'));
        const last = gd._fullData[k].x[0];
        await Plotly.animate(gd, ['0'], {{frame: {{duration: 0, redraw: true}},
                                          transition: {{duration: 0}}}});
        return [last, gd._fullData[k].x[0], gd._fullData[k].i.length];
    }})()"""
    report = browser.load_page(chromium, page, 900, 600, ready_js=READY, script=probe)
    assert report.ready and report.errors == [], report.messages
    last, first, faces = report.script_value
    assert last - first == pytest.approx(4.0, abs=1e-3)  # display x is world z
    assert faces > 0  # the faces stayed


def test_browser_check_catches_errors_and_remote_resources(tmp_path, chromium):
    bad = tmp_path / "bad.html"
    bad.write_text('<html><head><script src="https://cdn.example.org/lib.js"></script></head>'
                   '<body><p>x</p><script>console.error("boom"); missing();</script></body>'
                   "</html>")
    report = browser.load_page(chromium, bad, 400, 300)
    text = "\n".join(report.errors)
    assert "console.error: boom" in text
    assert "missing is not defined" in text
    assert "cdn.example.org" in text

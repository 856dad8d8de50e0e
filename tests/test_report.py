"""report.html in a real browser: headless Chromium, driven over the Chrome DevTools Protocol.

A small recording (~1k particles, a wall, a floating crate, a level gauge and a pressure sensor,
8 frames: tests/test_analyze.py's scene) is analysed, and its report.html opened in Chromium from
the file, as a user would. The page must load every picture (each <img> complete with a
naturalWidth > 0: a broken data: URI decodes to nothing and fails this, which
test_a_broken_picture_is_caught checks on purpose), fetch nothing but itself and its data: URIs
(every request the browser sends is recorded), show every section, and leave out with a
sentence what is missing (no render). A screenshot of each page is kept in pytest's tmp folder.

The browser is driven with tornado's websocket client (tornado comes with distributed): launch
chromium --headless --remote-debugging-port=0, read the port from DevToolsActivePort, open the
page target's websocket, send Page.navigate, wait for Page.loadEventFired, Runtime.evaluate the
images' state, Page.captureScreenshot. Skipped only when no chromium binary is found (CI
installs Debian's package: .ci/run). Run as a script it screenshots a page:
    python tests/test_report.py runs/coast/report.html docs/img/report_coast.png --height 2600 --colours 256
"""

import asyncio
import base64
import io
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

import pytest

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
WIDTH = 1280  # px, the window the pages are laid out in (a laptop screen's)
START_TIMEOUT = 60.0  # s: Chromium's first start on a busy 2-core machine takes several seconds
LOAD_TIMEOUT = 120.0  # s: a page of a few MB of base64 pictures decodes in well under this
IMAGES_JS = """JSON.stringify({
  title: document.title,
  text: document.body.innerText,
  sections: Array.from(document.querySelectorAll('h2')).map(h => h.id),
  images: Array.from(document.images).map(i => ({
    alt: i.alt, data: i.src.startsWith('data:image/png;base64,'), complete: i.complete,
    width: i.naturalWidth, height: i.naturalHeight})),
  links: Array.from(document.querySelectorAll('a[href]')).map(a => a.getAttribute('href')),
  absent: Array.from(document.querySelectorAll('.absent')).map(p => p.innerText),
  height: document.documentElement.scrollHeight})"""


def chromium_binary() -> str | None:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


@dataclass
class PageState:
    """What the browser saw of a page."""

    title: str
    text: str
    sections: list[str]
    images: list[dict]
    links: list[str]
    absent: list[str]
    height: int
    requests: list[str] = field(default_factory=list)  # every URL the page asked for
    screenshot: bytes = b""

    @property
    def broken(self) -> list[dict]:
        return [i for i in self.images if not (i["complete"] and i["width"] > 0 and i["height"] > 0)]


class DevTools:
    """One Chrome DevTools Protocol websocket: commands by id, the events kept."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.next_id = 0
        self.events: list[dict] = []

    async def call(self, method: str, timeout: float = LOAD_TIMEOUT, **params) -> dict:
        self.next_id += 1
        my_id = self.next_id
        await self.ws.write_message(json.dumps({"id": my_id, "method": method, "params": params}))
        while True:
            msg = await asyncio.wait_for(self.ws.read_message(), timeout)
            if msg is None:
                raise RuntimeError(f"chromium closed the DevTools connection during {method}")
            data = json.loads(msg)
            if data.get("id") == my_id:
                if "error" in data:
                    raise RuntimeError(f"{method}: {data['error']}")
                return data.get("result", {})
            self.events.append(data)

    async def wait_event(self, method: str, timeout: float = LOAD_TIMEOUT) -> dict:
        for e in self.events:
            if e.get("method") == method:
                return e
        while True:
            msg = await asyncio.wait_for(self.ws.read_message(), timeout)
            if msg is None:
                raise RuntimeError(f"chromium closed the DevTools connection waiting for {method}")
            data = json.loads(msg)
            self.events.append(data)
            if data.get("method") == method:
                return data


def open_page(page: Path, *, height: int | None = None, binary: str | None = None) -> PageState:
    """Load `page` (a file) in a fresh headless Chromium at WIDTH px and return what it saw, with
    a PNG screenshot of the whole page (of its top `height` px when given)."""
    binary = binary or chromium_binary()
    if binary is None:
        raise RuntimeError("no chromium binary found")
    with tempfile.TemporaryDirectory(prefix="tsim-chromium-") as profile:
        proc = subprocess.Popen(
            [
                binary,
                "--headless",
                "--no-sandbox",  # root in a container has no user namespaces for the sandbox
                "--disable-gpu",
                "--no-first-run",
                "--disable-extensions",
                "--remote-debugging-port=0",
                f"--user-data-dir={profile}",
                f"--window-size={WIDTH},900",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            port = _devtools_port(Path(profile) / "DevToolsActivePort", proc)
            return asyncio.run(_load(port, page.resolve().as_uri(), height))
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _devtools_port(path: Path, proc: subprocess.Popen) -> int:
    deadline = time.monotonic() + START_TIMEOUT
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"chromium exited with {proc.returncode} before it opened DevTools")
        try:
            return int(path.read_text().split()[0])
        except (OSError, IndexError, ValueError):
            time.sleep(0.1)
    raise RuntimeError(f"chromium did not open DevTools within {START_TIMEOUT} s")


async def _load(port: int, url: str, height: int | None) -> PageState:
    from tornado.websocket import websocket_connect

    with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30) as r:
        targets = json.load(r)
    target = next(t for t in targets if t.get("type") == "page")
    ws = await websocket_connect(target["webSocketDebuggerUrl"], max_message_size=1 << 30)
    try:
        dt = DevTools(ws)
        await dt.call("Page.enable")
        await dt.call("Network.enable")
        dt.events.clear()
        await dt.call("Page.navigate", url=url)
        await dt.wait_event("Page.loadEventFired")
        res = await dt.call("Runtime.evaluate", expression=IMAGES_JS, returnByValue=True)
        state = PageState(**json.loads(res["result"]["value"]))
        state.requests = [
            e["params"]["request"]["url"] for e in dt.events if e.get("method") == "Network.requestWillBeSent"
        ]
        # the window as tall as the page (no scrollbar narrows it), then its top `height` px
        await dt.call(
            "Emulation.setDeviceMetricsOverride",
            width=WIDTH,
            height=max(1, state.height),
            deviceScaleFactor=1,
            mobile=False,
        )
        top = max(1, state.height if height is None else min(height, state.height))
        clip = {"x": 0, "y": 0, "width": WIDTH, "height": top, "scale": 1}
        shot = await dt.call("Page.captureScreenshot", format="png", clip=clip, captureBeyondViewport=True)
        state.screenshot = base64.b64decode(shot["data"])
        return state
    finally:
        ws.close()


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


# ---------------------------------------------------------------------------------------- tests
needs_chromium = pytest.mark.skipif(
    chromium_binary() is None,
    reason="no chromium binary (apt-get install chromium; .ci/run installs it): report.html is checked "
    "in a real browser",
)


@pytest.fixture(scope="module", autouse=True)
def _restore_numba_threads():
    import numba

    n = numba.get_num_threads()
    yield
    numba.set_num_threads(n)


def _record(folder: Path, name: str, velocity: float) -> Path:
    from scenes import crate_run

    from tsim.record.recorder import record
    from tsim.sim.scene import parse_scene

    # tests/test_analyze.py's scene: the water thrown at the crate and the wall, a level gauge in
    # the tank and a pressure sensor on the wall's seaward face, so that every section shows
    tables = {
        **crate_run(name, wall_x=(0.45, 0.5), velocity=(velocity, 0, 0)),
        "gauge": [{"name": "G1", "at": [0.2, 0.1]}, {"name": "P1", "at": [0.45, 0.1, 0.05]}],
    }
    out = folder / f"{name}.mcap"
    result = record(parse_scene(tables), out=out, rerun="off", frames=8, threads=1, progress=False)
    assert result.status == "complete"
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("report")
    return {"a": _record(folder, "rep_a", 1.5), "b": _record(folder, "rep_b", 0.5)}


@pytest.fixture(scope="module")
def analysed(runs, tmp_path_factory):
    from tsim.analyze.pipeline import analyze

    return analyze(runs["a"], out_dir=tmp_path_factory.mktemp("out") / "rep_a", render=True)


def _check_page(state: PageState, folder: Path) -> None:
    """Every picture loaded, nothing fetched but the page, every relative link a file beside it."""
    assert state.images, "the page shows no picture"
    assert state.broken == [], f"pictures that did not load: {state.broken}"
    assert all(i["data"] for i in state.images), "a picture is not embedded as a data: URI"
    page_url = (folder / "report.html").resolve().as_uri()
    fetched = [u for u in state.requests if u != page_url and not u.startswith("data:")]
    assert fetched == [], f"the page fetched other resources: {fetched}"
    for href in state.links:
        assert not re.match(r"^[a-z][a-z0-9+.-]*:|^/", href), f"a link that is not relative: {href}"
        assert (folder / href).exists(), f"a link to a missing file: {href}"
    w, h = _png_size(state.screenshot)
    assert w == WIDTH and h >= min(600, state.height), (w, h)


@needs_chromium
def test_run_report_shows_every_picture_in_chromium(analysed) -> None:
    page = analysed.files["report"]
    state = open_page(page)
    shot = page.with_name("report_screenshot.png")
    shot.write_bytes(state.screenshot)
    print(f"screenshot: {shot}")
    _check_page(state, page.parent)
    # one <img> per picture the analysis wrote: overview, heatmap, the 4 hazard maps, the wall's
    # and the crate's force plots, the level and the pressure gauges' plots; not histogram.png,
    # which overview.png holds too
    pngs = {p.name for k, p in analysed.files.items() if k.endswith("_png") and k != "histogram_png"}
    assert {"overview.png", "heatmap.png", "hazard_depth.png", "wall.png", "crate.png", "level.png"} <= pngs
    assert len(state.images) == len(pngs), (len(state.images), sorted(pngs))
    assert state.sections == ["run", "overview", "hazard", "structures", "gauges", "surfaces", "files"]
    # the one piece this scene has not: a runup needs a terrain (the tank's floor is no ground)
    assert state.absent == ["Runup: absent (the run has no terrain, or no still-water level)."], state.absent
    s = analysed.summary
    assert state.title == f"{s['name']}: tsim run report"
    # the run's facts and the FEMA estimate beside the wall's force, as summary.json has them
    assert f"{s['initial_particles']:,} water particles" in state.text
    fema = s["hazard"]["structures"]["wall"]
    assert fema["drag_force"] is not None
    assert f"{fema['drag_force']:.4g} N" in state.text
    assert f"{s['surfaces']['wall']['impulse_magnitude']:.4g}" in state.text
    for key in ("particles_pvd", "parquet", "forces_csv", "gauges_csv", "summary"):
        rel = analysed.files[key].relative_to(page.parent).as_posix()
        assert rel in state.links, (key, state.links)
    assert "tsim view " in state.text


@needs_chromium
def test_a_broken_picture_is_caught(analysed, tmp_path: Path) -> None:
    """The check can fail: one picture's data: URI cut to garbage is one broken image."""
    html = analysed.files["report"].read_text(encoding="utf-8")
    broken, n = re.subn(
        r'src="data:image/png;base64,[^"]+"', 'src="data:image/png;base64,AAAA"', html, count=1
    )
    assert n == 1
    (tmp_path / "report.html").write_text(broken, encoding="utf-8")
    state = open_page(tmp_path / "report.html")
    assert len(state.broken) == 1, state.broken
    with pytest.raises(AssertionError, match="pictures that did not load"):
        _check_page(state, tmp_path)


@needs_chromium
def test_without_render_the_missing_pictures_are_said_absent(runs, tmp_path: Path) -> None:
    from tsim.analyze.pipeline import analyze

    result = analyze(runs["a"], out_dir=tmp_path / "rep", render=False)
    state = open_page(result.files["report"])
    _check_page(state, result.out_dir)
    assert "overview_png" not in result.files and "heatmap_png" not in result.files
    assert not any(i["alt"].startswith(("the free surface", "cumulative impulse")) for i in state.images)
    gone = [a for a in state.absent if not a.startswith("Runup")]  # the scene has no terrain
    assert len(gone) == 2 and all("not rendered: --no-render" in a for a in gone), state.absent


@needs_chromium
def test_compare_report_shows_the_difference_maps_and_the_table(runs, tmp_path: Path) -> None:
    from tsim.analyze import compare as C

    rows, result = C.compare(runs["a"], runs["b"], tmp_path, err=io.StringIO())
    state = open_page(tmp_path / "report.html")
    (tmp_path / "report_screenshot.png").write_bytes(state.screenshot)
    _check_page(state, tmp_path)
    heat, hz, diff = result["heatmaps"], result["hazard"], result["difference"]
    written = [heat["png"], heat["structures_png"], hz["depth_png"], hz["momentum_flux_png"]]
    written += [diff["png"]] if diff["written"] else []
    assert len(state.images) == len(written)
    for r in rows:  # each surface's row, with the reduction the table gives
        red = r.reduction("total_impulse")
        assert r.surface in state.text
        if red is not None:
            assert f"{red:.1f}" in state.text
    assert "wall" in result["hazard"]["structures"]
    assert state.sections == ["table", "hazard", "pictures", "files"]


def test_names_from_the_recording_are_escaped(analysed, tmp_path: Path) -> None:
    """A surface name is the recording's (untrusted): markup in it is text on the page."""
    from tsim.analyze.report import write_run_report

    evil = '<img src=x onerror="alert(1)">'
    summary = json.loads(json.dumps(analysed.summary))
    summary["name"] = evil
    summary["surfaces"] = {evil if k == "wall" else k: v for k, v in summary["surfaces"].items()}
    page = write_run_report(tmp_path, summary, {}, recording=tmp_path / "x.mcap", scene={})
    html = page.read_text(encoding="utf-8")
    assert evil not in html and "&lt;img src=x onerror=&#34;alert(1)&#34;&gt;" in html
    assert "<img" not in html  # no picture file given: none embedded, none broken
    assert html.count('class="absent"') >= 3


def main(argv: list[str]) -> int:
    """python tests/test_report.py PAGE.html OUT.png [--height PX]: a screenshot of the page as
    the tests take it (docs/img/report_*.png), after the same checks."""
    import argparse

    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("page", type=Path)
    p.add_argument("png", type=Path)
    p.add_argument("--height", type=int, help="the top HEIGHT px only (default: the whole page)")
    p.add_argument("--colours", type=int, help="quantize to this many colours (a smaller file for docs/)")
    args = p.parse_args(argv)
    state = open_page(args.page, height=args.height)
    _check_page(state, args.page.parent)
    shot = state.screenshot
    if args.colours:
        from PIL import Image  # Pillow comes with matplotlib

        img = Image.open(io.BytesIO(shot)).convert("RGB").quantize(args.colours, dither=Image.Dither.NONE)
        buf = io.BytesIO()
        img.save(buf, format="PNG", optimize=True)
        shot = buf.getvalue()
    args.png.write_bytes(shot)
    w, h = _png_size(shot)
    print(f"{args.png}: {w} x {h} px, {len(state.images)} pictures, {len(shot)} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

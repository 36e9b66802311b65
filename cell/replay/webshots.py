"""Screenshots of a recording in Rerun's web viewer, in headless Chromium (``cell replay RUN
--screenshots DIR``): what a user sees when opening the file, checked in a real browser.

For each timeline point the recording is cut there (every row with ``sim_time`` <= t, static data
kept, the file's layout), the cut is served over HTTP, the viewer (``rerun --serve-web``) opens it
and shows its last moment, and Chromium saves the page once two frames in a row are the same.
Needs ``chromium`` and ``chromedriver`` (Debian: ``apt-get install chromium chromium-driver``)
and the ``selenium`` package (``pip install 'cell[view]'``).
"""

from __future__ import annotations

import contextlib
import functools
import http.server
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from cell.errors import UserError
from cell.logging import entities as E
from cell.logging.rrdfile import (
    entity,
    keep_rows,
    layout_for,
    read_chunks,
    recording_ids,
    timeline_values,
    write_chunks,
)

CHROMIUM_FLAGS = (  # headless as root on a closed network (see docs/viewing.md)
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--force-device-scale-factor=1",
)


def find_browser() -> tuple[str, str] | None:
    """(chromium, chromedriver) when both are installed, else None."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (chromium, driver) if chromium and driver else None


def moments(chunks: list[Any], count: int = 3) -> list[int]:
    """Timeline points worth a look (``sim_time``, ns): when grasps were chosen (cloud, candidates
    and the chosen grasp are all on screen), spread over the recording, and its end."""
    chosen = sorted({int(t) for c in chunks if entity(c) == E.CHOSEN for t in (timeline_values(c, E.SIM_TIME) or [])})
    ends = [int(v.max()) for c in chunks if (v := timeline_values(c, E.SIM_TIME)) is not None and len(v)]
    last = max(ends, default=0)
    picks = [chosen[int(i)] for i in np.linspace(0, len(chosen) - 1, min(count - 1, len(chosen)))] if chosen else []
    return sorted({*picks, last})


def cut(chunks: list[Any], t_ns: int) -> list[Any]:
    """The rows at or before ``t_ns`` on ``sim_time``; static chunks and chunks without it kept."""
    out = []
    for c in chunks:
        t = None if c.is_static else timeline_values(c, E.SIM_TIME)
        kept = c if t is None else keep_rows(c, t <= t_ns)
        if kept is not None:
            out.append(kept)
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _CorsHandler(http.server.SimpleHTTPRequestHandler):
    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args: Any) -> None:  # quiet
        pass


@contextlib.contextmanager
def _file_server(folder: Path) -> Iterator[int]:
    port = _free_port()
    handler = functools.partial(_CorsHandler, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", port), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield port
    finally:
        server.shutdown()
        server.server_close()


@contextlib.contextmanager
def _web_viewer() -> Iterator[int]:
    """``rerun --serve-web`` (the viewer's page and its gRPC proxy) on free ports; yields the page's port."""
    exe = shutil.which("rerun")
    if exe is None:
        raise UserError("the `rerun` executable is not on PATH (pip install rerun-sdk)")
    web, grpc = _free_port(), _free_port()
    cmd = [exe, "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc), "--bind", "127.0.0.1"]
    # its own process group: `rerun` on PATH may be a wrapper that starts the viewer as a child
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        for _ in range(300):
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", web), timeout=0.2):
                break
            time.sleep(0.1)
        yield web
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


def _driver(browser: tuple[str, str], size: tuple[int, int]) -> Any:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = browser[0]
    for flag in (*CHROMIUM_FLAGS, f"--window-size={size[0]},{size[1]}"):
        opts.add_argument(flag)
    d = webdriver.Chrome(service=Service(browser[1]), options=opts)
    d.set_page_load_timeout(300)
    d.set_script_timeout(300)
    return d


def _forget(d: Any, origin: str) -> None:
    """Leave the page and clear what the viewer stored (it would reopen at the last time cursor)."""
    d.get("about:blank")
    d.execute_cdp_cmd("Storage.clearDataForOrigin", {"origin": origin, "storageTypes": "all"})


def _settled_png(d: Any, timeout_s: float, poll_s: float = 4.0) -> bytes:
    """A screenshot once the viewer has started and two in a row are the same."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        with contextlib.suppress(Exception):  # the page is busy while the viewer loads
            if d.execute_script("return !!window._handle"):
                break
        time.sleep(1.0)
    prev = b""
    while time.monotonic() - t0 < timeout_s:
        time.sleep(poll_s)
        png = d.get_screenshot_as_png()
        if png == prev:
            return png
        prev = png
    return prev


def screenshots(
    recording: Path,
    out_dir: Path,
    *,
    points: Sequence[int] | None = None,
    size: tuple[int, int] = (1600, 1000),
    timeout_s: float = 420.0,
) -> list[Path]:
    """PNG screenshots of ``recording`` in the web viewer at ``points`` (``sim_time`` ns; default
    ``moments``), named ``t<seconds>.png`` in ``out_dir``."""
    browser = find_browser()
    if browser is None:
        raise UserError("screenshots need chromium and chromedriver (apt-get install -y chromium chromium-driver)")
    try:
        import selenium  # noqa: F401
    except ImportError:
        raise UserError("screenshots need the selenium package: pip install 'cell[view]'") from None
    chunks = read_chunks(recording)
    ids = recording_ids(recording) or ("cell", recording.stem)
    layout = layout_for(chunks, follow=True)  # a cut opens at its end: the moment it was cut at
    out_dir.mkdir(parents=True, exist_ok=True)
    cuts = out_dir / ".cuts"
    cuts.mkdir(exist_ok=True)
    pts = list(points) if points is not None else moments(chunks)
    names = []
    for t in pts:
        name = f"t{t / 1e9:08.3f}"
        # an application of its own per cut: the viewer keeps one time cursor per application
        app = f"{ids[0]}-{name.replace('.', '_')}"
        write_chunks(cuts / f"{name}.rrd", cut(chunks, t), layout, application_id=app, recording_id=name)
        names.append(name)
    shots = []
    try:
        with _file_server(cuts) as files, _web_viewer() as web:
            d = _driver(browser, size)
            try:
                for name in names:
                    _forget(d, f"http://127.0.0.1:{web}")
                    url = quote(f"http://127.0.0.1:{files}/{name}.rrd", safe="")
                    d.get(f"http://127.0.0.1:{web}/?url={url}&renderer=webgl&persist=0")
                    png = out_dir / f"{name}.png"
                    png.write_bytes(_settled_png(d, timeout_s))
                    shots.append(png)
            finally:
                d.quit()
    finally:
        shutil.rmtree(cuts, ignore_errors=True)
    return shots

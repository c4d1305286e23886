"""Headless Chromium on a replay file: screenshots and the viewer's published state.

No server and no debugging port: Chromium opens the ``file://`` URL, runs the page for a
bounded virtual time, then writes a PNG (``--screenshot``) or the final DOM
(``--dump-dom``), from which :func:`viewer_state` reads the JSON the page keeps in
``<pre id="viewer-state">`` (see replay.html).
"""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

__all__ = ["BrowserError", "find_chromium", "page_dom", "page_url", "screenshot", "viewer_state"]

#: the Debian package's names for the binary
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
#: virtual time the page gets to load three.js and draw (ms); it runs faster than real time
PAGE_BUDGET_MS = 10000
#: wall-clock limit of one browser call (s)
BROWSER_TIMEOUT_S = 120
#: WebGL without a GPU: ANGLE on SwiftShader, the software renderer Chromium ships
SOFTWARE_GL = ("--use-angle=swiftshader", "--enable-unsafe-swiftshader")

_STATE = re.compile(r'<pre id="viewer-state">(.*?)</pre>', re.S)
_ERROR = re.compile(r'<pre id="viewer-error">(.*?)</pre>', re.S)


class BrowserError(RuntimeError):
    """Chromium failed, timed out, or the page reported an error."""


def find_chromium() -> str | None:
    """Path of a Chromium binary on PATH, or None."""
    return next((p for p in map(shutil.which, CHROMIUM_NAMES) if p), None)


def _run(url: str, mode: list[str], size: tuple[int, int], chromium: str | None) -> str:
    exe = chromium or find_chromium()
    if exe is None:
        raise BrowserError("no Chromium on PATH (Debian: apt-get install chromium)")
    with tempfile.TemporaryDirectory(prefix="acms-chromium-") as profile:
        args = [
            exe,
            "--headless",
            "--no-first-run",
            "--disable-extensions",
            "--disable-dev-shm-usage",
            f"--user-data-dir={profile}",
            f"--window-size={size[0]},{size[1]}",
            "--hide-scrollbars",
            f"--virtual-time-budget={PAGE_BUDGET_MS}",
            *SOFTWARE_GL,
            *mode,
            url,
        ]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            args.insert(1, "--no-sandbox")  # Chromium refuses to start as root with its sandbox
        try:
            done = subprocess.run(args, capture_output=True, text=True, timeout=BROWSER_TIMEOUT_S, cwd=profile)
        except subprocess.TimeoutExpired as e:
            raise BrowserError(f"Chromium took over {BROWSER_TIMEOUT_S} s on {url}") from e
    if done.returncode != 0:
        raise BrowserError(f"Chromium exited with {done.returncode}: {done.stderr[-2000:]}")
    return done.stdout


def page_url(path: Path, **fragment) -> str:
    """file:// URL of path with a #key=value&... fragment (the viewer's t, camera, ...)."""
    frag = "&".join(f"{k}={v}" for k, v in fragment.items())
    return Path(path).resolve().as_uri() + (f"#{frag}" if frag else "")


def screenshot(
    path: Path, png: Path, size: tuple[int, int] = (1280, 800), chromium: str | None = None, **fragment
) -> Path:
    """PNG of the replay at path as the viewer shows it with fragment (e.g. t=12.5)."""
    png = Path(png).resolve()
    _run(page_url(path, **fragment), [f"--screenshot={png}"], size, chromium)
    if not png.is_file():
        raise BrowserError(f"Chromium wrote no screenshot {png}")
    return png


def page_dom(
    path: Path, size: tuple[int, int] = (800, 600), chromium: str | None = None, png: Path | None = None, **fragment
) -> str:
    """The page's DOM (HTML) after it ran with fragment (e.g. t=12.5); with ``png``, the
    same page's screenshot too (one browser run)."""
    mode = ["--dump-dom"] + ([f"--screenshot={Path(png).resolve()}"] if png is not None else [])
    dom = _run(page_url(path, **fragment), mode, size, chromium)
    if png is not None and not Path(png).is_file():
        raise BrowserError(f"Chromium wrote no screenshot {png}")
    return dom


def viewer_state(
    path: Path,
    size: tuple[int, int] = (800, 600),
    chromium: str | None = None,
    png: Path | None = None,
    dom: str | None = None,
    **fragment,
) -> dict:
    """The viewer's state (JSON of <pre id="viewer-state">) after it drew the frame at
    fragment's t (or in ``dom``, a :func:`page_dom` of it); with ``png``, the same page's
    screenshot too (one browser run). An error the page reported is a BrowserError."""
    dom = page_dom(path, size, chromium, png, **fragment) if dom is None else dom
    error = _ERROR.search(dom)
    if error and error.group(1).strip():
        raise BrowserError(f"the page reported: {html.unescape(error.group(1))}")
    state = _STATE.search(dom)
    if not state or not state.group(1).strip():
        raise BrowserError("the page drew nothing (no viewer state): WebGL unavailable?")
    return json.loads(html.unescape(state.group(1)))

"""A headless Chromium for the browser tests and :mod:`limbctl.serve.measure` (Playwright, system browser).

Debian's ``chromium`` package (``apt-get install chromium``), driven by Playwright for
Python through ``executable_path``: Playwright's own browser download is never used.
Headless WebGL runs on SwiftShader, Chromium's software GL.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

CHROMIUM_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader")
"""Flags of every launch: headless, no network of its own, software WebGL."""


def find_chromium() -> str | None:
    """Path of the system Chromium (``$LIMBCTL_CHROMIUM``, else ``chromium`` on PATH), or None."""
    env = os.environ.get("LIMBCTL_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    for name in ("chromium", "chromium-browser"):
        p = shutil.which(name)
        if p:
            return p
    return None


def why_unavailable() -> str | None:
    """None if a headless browser can be driven, else the reason in one line."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright for Python is not installed (pip install playwright)"
    if find_chromium() is None:
        env = os.environ.get("LIMBCTL_CHROMIUM")
        if env:
            return f"LIMBCTL_CHROMIUM={env} is not a file"
        return "no chromium on PATH (apt-get install chromium)"
    return None


def launch(playwright, viewport=(1100, 760)):
    """A persistent context with a fresh user-data dir; ``context.close()`` removes nothing else."""
    user_dir = tempfile.mkdtemp(prefix="limbctl-chromium-")
    return playwright.chromium.launch_persistent_context(
        user_dir, executable_path=find_chromium(), args=list(CHROMIUM_ARGS), headless=True,
        viewport={"width": viewport[0], "height": viewport[1]})

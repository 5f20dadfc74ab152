"""How the live page performs, measured in a real headless browser (for ``limbctl bench``).

:func:`measure` starts a server on a free port of 127.0.0.1, opens the page in
headless Chromium (:mod:`limbctl.serve.browser`), plays the motion and reports
what the page itself counted: frames received per second, bytes per frame, and
the latency from a push being sent (the page's button) to the first frame that
carries it (the frame's ``ack``, see :mod:`limbctl.serve.protocol`), measured
with the page's ``performance.now()``.
"""

from __future__ import annotations

import statistics
import time

from limbctl.errors import LimbctlError


def measure(duration_s: float = 5.0, pushes: int = 5, motion: str = "wave") -> dict:
    """Frames/s, B/frame and push latency [ms] of the live page; raises if no browser.

    Returns a dict: ``fps_received``, ``bytes_per_frame``, ``push_latency_ms`` (median, max,
    all), ``server_real_time_factor``, ``server_frames``, ``lag_drops``.
    """
    from limbctl.serve import browser

    why = browser.why_unavailable()
    if why:
        raise LimbctlError(f"serve measurement: {why}")
    from playwright.sync_api import sync_playwright

    from limbctl.serve.live import LiveAvatar
    from limbctl.serve.server import LiveServer

    srv = LiveServer(LiveAvatar(motion), port=0).start_background()
    try:
        with sync_playwright() as p:
            ctx = browser.launch(p)
            try:
                page = ctx.new_page()
                page.goto(srv.url)
                page.wait_for_function("window.limbctl && window.limbctl.frames > 0", timeout=20000)
                page.click("#play")
                time.sleep(1.0)  # warm-up: Numba kernels loaded, the page's first renders done
                f0 = page.evaluate("[window.limbctl.frames, window.limbctl.bytes, performance.now()]")
                time.sleep(duration_s)
                f1 = page.evaluate("[window.limbctl.frames, window.limbctl.bytes, performance.now()]")
                lat = []
                for _ in range(pushes):
                    n = page.evaluate("window.limbctl.pushLatencyMs.length")
                    page.click("#push")
                    page.wait_for_function(f"window.limbctl.pushLatencyMs.length > {n}", timeout=10000)
                    time.sleep(0.8)
                lat = page.evaluate("window.limbctl.pushLatencyMs")
                stats = srv.runner.snapshot()
            finally:
                ctx.close()
    finally:
        srv.stop_background()
    frames = f1[0] - f0[0]
    return {"fps_received": frames / ((f1[2] - f0[2]) / 1000.0),
            "bytes_per_frame": (f1[1] - f0[1]) / max(frames, 1),
            "push_latency_ms": {"median": statistics.median(lat), "max": max(lat), "all": lat},
            "server_real_time_factor": stats["real_time_factor"], "server_frames": stats["frames"],
            "lag_drops": stats["lag_drops"], "duration_s": duration_s}

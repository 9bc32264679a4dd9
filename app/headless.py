"""Headless Chromium for the dashboard: what the browser tests, the dashboard benchmark and
`make screenshot` launch. Debian's chromium draws viser's WebGL with SwiftShader (no GPU here)."""

from __future__ import annotations

import socket

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--enable-unsafe-swiftshader"]


def free_port() -> int:
    """A loopback port nothing listens on now (for a dashboard or a Ray node started next)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]

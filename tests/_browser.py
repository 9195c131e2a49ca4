"""Debian's Chromium for the browser tests (driven by Playwright, headless): where it is, the flags it
is started with, and the mark that skips a test where it is absent (``from _browser import ...``).

CI installs it with ``scripts/ci_browser_setup.sh``; never ``playwright install``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

__all__ = ["CHROMIUM", "ARGS", "needs_chromium"]

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

needs_chromium = pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is absent (install it with scripts/ci_browser_setup.sh)"
)

"""Headless Chromium (Debian's package) through Playwright, for the tests that look at a page.

Without Chromium or Playwright the test that asks is skipped, with the reason (.ci/run installs
both).
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
#: the flags this machine's closed network needs (no background connections, no GPU, no sandbox as root)
CHROMIUM_ARGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


def require_browser() -> None:
    """Skip the calling test, saying why, where there is no Chromium or no Playwright."""
    if CHROMIUM is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium; .ci/run installs it)")
    pytest.importorskip(
        "playwright.sync_api", reason="playwright is a test dependency (pip install -e '.[test]')"
    )


@contextmanager
def chromium() -> Iterator[object]:
    """A launched headless Chromium (Playwright's Browser), closed on leaving."""
    require_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()

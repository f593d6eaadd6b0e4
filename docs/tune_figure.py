"""The tuning page's figure: the paper's move with the smoother, as a browser shows the page.

    python docs/tune_figure.py [OUT.png]

Starts ``robotrack tune --port 0 --no-browser`` in a child process, opens the page in headless
Chromium (Debian's package, driven by Playwright: the test extras), chooses the paper's
smoother (tau = 0.05 s) and, once the page shows its run, saves a screenshot of 1400 x 1500
pixels (default results/tune.png). The PNG carries the page's text as it showed it (the
controls' labels and values, the metrics, the closed loop, each plot's title, axes and legend;
the run's time as ``<time>``) under the key ``robotrack:page``: the tests compare that text, and
the image's size, with docs/tune.png's. Stops the server with Ctrl-C.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]  # fmt: skip
SIZE = {"width": 1400, "height": 1500}
#: the page's text: every label, input, table and pane (in open shadow roots too), and the Bokeh plots
TEXT_JS = """() => {
  const deep = (root, selector) => {
    const found = [...root.querySelectorAll(selector)];
    for (const element of root.querySelectorAll("*"))
      if (element.shadowRoot) found.push(...deep(element.shadowRoot, selector));
    return found;
  };
  const lines = [];
  for (const element of deep(document, "label, input, select, button, table, .loop-table, .refusal, p")) {
    const box = element.getBoundingClientRect();
    if (box.width === 0 || box.height === 0) continue;
    const field = element.tagName === "INPUT" || element.tagName === "SELECT";
    const text = field ? element.value : element.innerText;
    if (text && text.trim()) lines.push(`${Math.round(box.x)},${Math.round(box.y)} ${text.trim()}`);
  }
  for (const doc of Bokeh.documents)
    for (const m of doc._all_models.values()) {
      if (m.type !== "Figure" || !m.name) continue;
      const legend = m.center.find(x => x.type === "Legend");
      const items = legend ? legend.items.filter(i => i.visible).map(i => i.label.value) : [];
      const axes = `${m.below[0].axis_label} | ${m.left[0].axis_label}`;
      lines.push(`${m.name}: ${m.title.text} | ${axes} | ${items}`);
    }
  return [...new Set(lines)].sort().join("\\n");
}"""


def main(path: Path) -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        sys.exit("tune_figure: no Chromium on this machine (apt-get install chromium)")
    from PIL import Image, PngImagePlugin
    from playwright.sync_api import sync_playwright

    log = path.with_suffix(".log")
    path.parent.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, "-c", "from orchestrator.cli import console; console()", "tune", "--port", "0",
               "--no-browser"]  # fmt: skip
    with log.open("w") as output:
        server = subprocess.Popen(command, stdout=output, stderr=subprocess.STDOUT, env=dict(os.environ))
    try:
        url = _wait_for(server, log)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium, args=ARGS)
            page = browser.new_page(viewport=SIZE)
            page.goto(url)
            page.locator(".metrics-table").wait_for(timeout=120_000)
            before = page.locator(".metric-1 .value").inner_text()
            page.locator(".shaper-input select").select_option("smoother")
            deadline = time.monotonic() + 120
            while page.locator(".metric-1 .value").inner_text() == before:
                if time.monotonic() > deadline:
                    sys.exit(f"tune_figure: the page did not run the smoother ({log.read_text()[-2000:]})")
                time.sleep(0.05)
            time.sleep(2.0)  # the plots follow the table in the same update
            text = re.sub(r"updated in \d+ ms", "updated in <time> ms", page.evaluate(TEXT_JS))
            shot = path.with_suffix(".part.png")
            page.screenshot(path=str(shot), full_page=False)
            browser.close()
        info = PngImagePlugin.PngInfo()
        info.add_itxt("robotrack:page", text)
        with Image.open(shot) as image:
            image.save(path, pnginfo=info)
        shot.unlink()
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
        log.unlink(missing_ok=True)
    print(f"figure: {path} (the page on the paper's move with the smoother tau = 0.05 s)")


def _wait_for(server: subprocess.Popen, log: Path) -> str:
    """The page's address, once it answers."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        served = re.search(r"serving (http://\S+/)", log.read_text())
        if served:
            try:
                urllib.request.urlopen(served.group(1), timeout=2).read()
                return served.group(1)
            except OSError:
                pass
        if server.poll() is not None:
            break
        time.sleep(0.2)
    sys.exit(f"tune_figure: the server did not start:\n{log.read_text()}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results") / "tune.png")

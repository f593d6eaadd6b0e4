"""The tuning page's update latency: from a change of a control to the new metric on the page.

    python benchmarks/bench_tune.py [--changes N] [--port P]

Starts ``robotrack tune --no-browser`` in a child process, opens the page in headless Chromium
(Debian's package, driven by Playwright), sets the smoother and then changes its time constant
N times, between 0.020 s and 0.012 s (two values whose residual vibrations differ: the metric
moves in whole encoder counts), and times each from the keystroke to the page showing the new
residual vibration; prints the median and the range, and the server's own time per run (the
page's status line). Needs chromium and the test extras (playwright).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import time
import urllib.request

ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--changes", type=int, default=20)
    parser.add_argument("--port", type=int, default=0, help="default: a free one")
    args = parser.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        sys.exit("bench_tune: no chromium on this machine (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    port = args.port
    if not port:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
    command = [sys.executable, "-c", "from orchestrator.cli import console; console()", "tune", "--port",
               str(port), "--no-browser"]  # fmt: skip
    server = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ)
    )
    url = f"http://127.0.0.1:{port}/"
    try:
        for _ in range(300):
            try:
                urllib.request.urlopen(url, timeout=2).read()
                break
            except OSError:
                time.sleep(0.2)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium, args=ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1500})
            page.goto(url)
            page.locator(".metrics-table").wait_for(timeout=120_000)
            value = page.locator(".metric-1 .value")

            def change(action) -> float:
                before = value.inner_text()
                start = time.perf_counter()
                action()
                while value.inner_text() == before:
                    if time.perf_counter() - start > 120:
                        status = " ".join(page.get_by_text("updated in ").all_text_contents())
                        raise SystemExit(f"bench_tune: the metric stayed {before!r} for 120 s ({status})")
                    time.sleep(0.005)
                return time.perf_counter() - start

            change(lambda: page.locator(".shaper-input select").select_option("smoother"))
            field = page.locator(".tau-input input")
            latencies, server_times = [], []
            for i in range(args.changes):
                # two values whose metrics differ (it moves in whole encoder counts): every change shows
                tau = ("0.020", "0.012")[i % 2]
                latencies.append(change(lambda tau=tau: (field.fill(tau), field.press("Enter"))))
                for status in page.get_by_text("updated in ").all_text_contents():  # the status line
                    server_times.append(float(status.split("updated in ")[1].split(" ms")[0]))
            browser.close()
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    ms = [1e3 * x for x in latencies]
    print(
        f"bench_tune: {args.changes} changes of the smoother's time constant "
        "on the paper's move (rigid plant)"
    )
    print(f"  change -> new metric on the page: median {statistics.median(ms):.0f} ms "
          f"(min {min(ms):.0f}, max {max(ms):.0f})")  # fmt: skip
    if server_times:
        print(
            "  of which the run itself (the page's status line): "
            f"median {statistics.median(server_times):.0f} ms"
        )


if __name__ == "__main__":
    main()

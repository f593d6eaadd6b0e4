"""The tuning page in a real browser: headless Chromium (Debian's package) driven by Playwright.

The server runs in a child process (``robotrack tune --no-browser``), as a user starts it. The
test opens the page, changes the shaper and the smoother's time constant, waits for the residual
vibration to change to what ``robotrack run`` prints for the same settings (the downloaded
scenario, run on the command line), checks a refusal keeps the last good result, that two tabs
keep their own state, saves a screenshot, and stops the server with Ctrl-C. Without Chromium or
Playwright it is skipped, with the reason (.ci/run installs both).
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

import pytest

from orchestrator.cli import main
from orchestrator.tune.command import check_address, settings_from_scenario
from orchestrator.tune.model import Evaluator, Settings, evaluate, scenario_toml

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
#: the flags this machine's closed network needs (no background connections, no GPU, no sandbox as root)
CHROMIUM_ARGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
VIBRATION = re.compile(r"residual vibration\s+([0-9.]+) mm")


def test_the_settings_become_a_scenario_that_robotrack_run_accepts(build_dir, tmp_path, capsys):
    settings = Settings(shaper="smoother", smoother_time_constant=0.02, kd=1.2)
    path = tmp_path / "tuned.toml"
    path.write_text(scenario_toml(settings))
    assert settings_from_scenario(path) == settings
    assert main(["run", str(path), "--output-file", str(tmp_path / "run.csv")]) == 0
    printed = float(VIBRATION.search(capsys.readouterr().out).group(1))
    assert printed == round(evaluate(settings).metrics.residual_vibration * 1e3, 4)


def test_the_pages_loaded_fmus_give_what_a_fresh_run_gives(build_dir):
    """The page's Evaluator keeps the FMUs loaded between runs: every change of settings (gains,
    shaper, move, plant, step) gives the rows of a run on freshly instantiated FMUs, bit for bit."""
    sequence = [
        Settings(),
        Settings(shaper="smoother", smoother_time_constant=0.02, kd=1.2),
        Settings(plant="compliant", shaper="zv"),
        Settings(ki=0.0, distance=0.2, step_size=5e-4, algorithm="jacobi"),
        Settings(),
    ]
    evaluator = Evaluator()
    try:
        for settings in sequence:
            kept, fresh = evaluator.evaluate(settings), evaluate(settings)
            assert kept.result.rows.tobytes() == fresh.result.rows.tobytes(), settings
            assert kept.result.columns == fresh.result.columns
            assert kept.vibration == fresh.vibration
    finally:
        evaluator.close()
    with pytest.raises(RuntimeError, match="closed"):
        evaluator.evaluate(Settings())


@pytest.mark.parametrize(
    ("host", "port", "message"),
    [
        ("127.0.0.1", -1, "--port -1: a TCP port is 1 to 65535 (0: any free one)"),
        ("127.0.0.1", 65536, "--port 65536: a TCP port is 1 to 65535"),
        ("my host", 5006, "--host 'my host': an IP address"),
    ],
)
def test_bad_addresses_are_refused(host, port, message):
    assert message in check_address(host, port)


@pytest.fixture(scope="module")
def server(build_dir, tmp_path_factory):
    if CHROMIUM is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium; .ci/run installs it)")
    pytest.importorskip(
        "playwright.sync_api", reason="playwright is a test dependency (pip install -e '.[test]')"
    )
    log = tmp_path_factory.mktemp("tune") / "server.log"
    handle = log.open("w")
    # --port 0: the command picks a free port and names it in its first line
    process = subprocess.Popen(
        [sys.executable, "-c", "from orchestrator.cli import console; console()", "tune", "--port", "0",
         "--no-browser"],
        stdout=handle, stderr=subprocess.STDOUT, env=dict(os.environ),
    )  # fmt: skip
    deadline = time.monotonic() + 60
    url = None
    while True:
        if url is None:
            served = re.search(r"serving (http://127\.0\.0\.1:(\d+)/)", log.read_text())
            url = served and served.group(1)
            if url:
                assert int(served.group(2)) > 0, log.read_text()
        try:
            if url:
                urllib.request.urlopen(url, timeout=2).read()
                break
        except OSError:
            pass
        if process.poll() is not None or time.monotonic() > deadline:
            raise AssertionError(f"the server did not start:\n{log.read_text()}")
        time.sleep(0.2)
    yield url, process, log
    if process.poll() is None:
        process.kill()
    handle.close()


@pytest.fixture(scope="module")
def browser(server):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


def _open(browser, url):
    page = browser.new_page(viewport={"width": 1400, "height": 1500}, accept_downloads=True)
    page.goto(url)
    page.locator(".metrics-table").wait_for(timeout=60_000)
    return page


def _vibration(page) -> str:
    return page.locator(".metric-1 .value").inner_text()


def _wait_for_change(page, before: str, timeout: float = 60.0) -> str:
    deadline = time.monotonic() + timeout
    while (now := _vibration(page)) == before:
        assert time.monotonic() < deadline, f"the metric stayed {before!r}"
        time.sleep(0.05)
    return now


def _set(page, css: str, value: str):
    field = page.locator(f".{css} input")
    field.fill(value)
    field.press("Enter")


def test_the_page_runs_the_fmus_and_agrees_with_robotrack_run(server, browser, tmp_path):
    url, _, log = server
    page = _open(browser, url)
    assert _vibration(page) == "0.2494 mm", "the paper's move with the original gains (README)"
    before = _vibration(page)
    page.locator(".shaper-input select").select_option("smoother")
    after_smoother = _wait_for_change(page, before)
    _set(page, "tau-input", "0.02")
    shown = _wait_for_change(page, after_smoother)
    with page.expect_download() as download:
        page.locator(".download-scenario button").click()
    scenario = tmp_path / "tuned.toml"
    download.value.save_as(scenario)
    command = [sys.executable, "-c", "from orchestrator.cli import console; console()", "run", str(scenario),
               "--output-file", str(tmp_path / "cli.csv")]  # fmt: skip
    cli = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr
    assert f"{VIBRATION.search(cli.stdout).group(1)} mm" == shown, (cli.stdout, shown)
    with page.expect_download() as download:
        page.locator(".download-csv button").click()
    rows = tmp_path / "page.csv"
    download.value.save_as(rows)
    assert rows.read_text().splitlines()[1:] == (tmp_path / "cli.csv").read_text().splitlines()[1:]
    page.screenshot(path=str(tmp_path / "tune.png"), full_page=True)
    target = os.environ.get("ROBOTRACK_TUNE_SCREENSHOT")  # docs/tune.png is made by setting it
    if target:
        page.screenshot(path=target, full_page=False)
    assert (tmp_path / "tune.png").stat().st_size > 50_000


def test_a_refused_value_shows_the_fmus_message_and_keeps_the_last_result(server, browser):
    url, _, _ = server
    page = _open(browser, url)
    page.locator(".shaper-input select").select_option("zv")
    good = _wait_for_change(page, "0.2494 mm")
    _set(page, "damping-input", "1.5")
    message = (
        "trajectory: parameter shaper_damping = 1.5 is out of range: it must be < 1.0 (an underdamped mode)"
    )
    page.get_by_text(message).wait_for(timeout=60_000)  # the FMU's own words, on the page
    assert _vibration(page) == good, "the last good result stays"


def test_two_tabs_keep_their_own_state(server, browser):
    url, _, _ = server
    first, second = _open(browser, url), _open(browser, url)
    _set(first, "kd-input", "1.92")
    _wait_for_change(first, "0.2494 mm")
    time.sleep(1.0)
    assert _vibration(second) == "0.2494 mm"
    assert second.locator(".kd-input input").input_value() == "0.96"


def test_ctrl_c_stops_the_server_cleanly(server, browser):
    _, process, log = server
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=30) == 0, log.read_text()
    assert "robotrack tune: stopped" in log.read_text()

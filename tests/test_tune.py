"""The tuning page in a real browser: headless Chromium (Debian's package) driven by Playwright.

The server runs in a child process (``robotrack tune --no-browser``), as a user starts it. The
test opens the page, changes the shaper and the smoother's time constant, waits for the residual
vibration to change to what ``robotrack run`` prints for the same settings (the downloaded
scenario, run on the command line), checks a refusal keeps the last good result and leaves every
control's label inside the controls, that the end-effector shows on the compliant plant only, that
the page shows one system of units at a time (SI, or the paper's inches) and switches without a
run, that two tabs keep their own state, saves a screenshot, and stops the server with Ctrl-C
(exit status 130). The Bokeh plots are read from the page's own document (BokehJS's models).
Without Chromium or Playwright it is skipped, with the reason (.ci/run installs both).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request

import pytest
from browser import chromium, require_browser

from orchestrator.cli import main
from orchestrator.tune.command import check_address, settings_from_scenario
from orchestrator.tune.model import Evaluator, Settings, evaluate, scenario_toml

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


def test_the_pages_units_show_si_values_in_each_system_and_read_back_the_same_doubles():
    from orchestrator.system.track import INCH, LB_IN
    from orchestrator.tune.units import UNIT_SYSTEMS

    si, inch = UNIT_SYSTEMS["SI"], UNIT_SYSTEMS["inch (the paper's)"]
    assert (si.move.shown(17.5 * INCH), inch.move.shown(17.5 * INCH)) == (0.4445, 17.5)
    assert inch.move.shown(20000.0 * INCH) == 20000.0 and si.move.shown(20000.0 * INCH) == 508.0
    assert si.small.text(0.2494e-3) == "0.2494 mm" and inch.small.text(0.2494e-3) == "9.82 mil"
    assert inch.torque.text(LB_IN) == "1.000 lb.in" and si.torque.text(None) == "n/a"
    assert {system.small.symbol for system in UNIT_SYSTEMS.values()} == {"mm", "mil"}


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
    require_browser()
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
    with chromium() as launched:
        yield launched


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
    assert _vibration(page) == "0.2494 mm", "the paper's move with the original gains (docs/run.md)"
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
    assert (tmp_path / "tune.png").stat().st_size > 50_000


#: the page's Bokeh figures, by name: the title, the y axis's label, the legend's entries that show
PLOTS_JS = """() => {
  const plots = {};
  for (const doc of Bokeh.documents) {
    for (const m of doc._all_models.values()) {
      if (m.type !== "Figure" || !m.name || !m.name.endsWith("-plot")) continue;
      const legend = m.center.find(x => x.type === "Legend");
      plots[m.name] = {
        title: m.title.text, y: m.left[0].axis_label, x: m.below[0].axis_label,
        legend: legend ? legend.items.filter(i => i.visible).map(i => i.label.value) : [],
      };
    }
  }
  return plots;
}"""
#: the controls' labels (and the conventions' note): those left of the controls column's right edge,
#: found in open shadow roots too (Panel's widgets live there); each with its text and whether it
#: overflows (its text wider than its box, or its box past the column)
CONTROLS_JS = """() => {
  const deep = (root, selector) => {
    const found = [...root.querySelectorAll(selector)];
    for (const element of root.querySelectorAll("*"))
      if (element.shadowRoot) found.push(...deep(element.shadowRoot, selector));
    return found;
  };
  const column = deep(document, ".controls")[0].getBoundingClientRect();
  const labels = [];
  for (const label of deep(document, "label, .convention-note")) {
    const box = label.getBoundingClientRect();
    if (box.width === 0 || box.left >= column.right) continue;  // hidden, or not a control's
    const overflows = label.scrollWidth > label.clientWidth + 1 || box.right > column.right + 0.5;
    labels.push({text: label.innerText, overflows, right: box.right});
  }
  return {labels, column: column.right};
}"""


def _plots(page) -> dict:
    return page.evaluate(PLOTS_JS)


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
    # issue 33, item 4: the gain convention's label ran over the metrics table after a refusal
    controls = page.evaluate(CONTROLS_JS)
    assert len(controls["labels"]) >= 15, controls
    assert [label for label in controls["labels"] if label["overflows"]] == [], controls["column"]
    table = page.locator(".metrics-table").bounding_box()
    assert table["x"] >= controls["column"], "the views start right of the controls"
    note = page.get_by_text("a Galil controller's KD register value is KD/T").bounding_box()
    assert note["x"] + note["width"] <= controls["column"], (
        "the conventions, said where the gains are entered"
    )


def test_the_end_effector_shows_on_the_compliant_plant_only(server, browser):
    """Issue 33, item 4: the rigid plant's legends had an empty "end-effector" entry; the compliant
    plant's baseline and following error were the encoder's only."""
    url, _, _ = server
    page = _open(browser, url)
    rigid = _plots(page)
    assert rigid["position-plot"]["legend"] == ["command", "baseline: encoder", "encoder"]
    assert rigid["residual-plot"]["legend"] == ["baseline: encoder", "encoder"]
    assert rigid["error-plot"]["legend"] == ["command - encoder"]
    assert "end-effector" not in page.locator(".metrics-table").inner_text()
    page.locator(".plant-input button", has_text="compliant").click()
    assert _wait_for_change(page, "0.2494 mm") == "1.1500 mm", "the end-effector's, as robotrack run prints"
    time.sleep(1.0)  # the plots follow the table in the same update
    compliant = _plots(page)
    assert compliant["position-plot"]["legend"] == [
        "command", "baseline: encoder", "baseline: end-effector", "encoder", "end-effector"
    ]  # fmt: skip
    assert compliant["residual-plot"]["legend"] == [
        "baseline: encoder", "baseline: end-effector", "encoder", "end-effector"
    ]  # fmt: skip
    assert compliant["error-plot"]["legend"] == ["command - encoder", "command - end-effector"]
    rows = page.locator(".metrics-table").inner_text()
    rows_shown = (
        "residual vibration (end-effector)\t1.1500 mm\t1.1500 mm",
        "residual vibration (encoder)\t0.2494 mm",
        "final error (end-effector)",
    )
    for row in rows_shown:
        assert row in rows, rows
    names = [line.split("\t")[0] for line in rows.splitlines()[1:]]
    assert names == [
        "commanded motion time",
        "residual vibration (end-effector)",
        "final error (end-effector)",
        "residual vibration (encoder)",
        "settling time (encoder)",
        "final error (encoder)",
    ], "the end-effector's rows, then the encoder's"


def test_one_system_of_units_per_page_with_a_switch(server, browser, tmp_path):
    """Issue 33, item 4: the page mixed in, mm and the command line's SI. SI by default; the switch
    shows the same run in the paper's inches (in, mil, lb.in) without running it again, and back."""
    url, _, _ = server
    page = _open(browser, url)
    status = page.locator(".status").inner_text()

    def shown() -> str:
        texts = [label["text"] for label in page.evaluate(CONTROLS_JS)["labels"]]
        texts.append(page.locator(".metrics-table").inner_text())
        for plot in _plots(page).values():
            texts += [plot["y"], plot["x"]]
        return "\n".join(texts)

    def scenario() -> str:
        with page.expect_download() as download:
            page.locator(".download-scenario button").click()
        path = tmp_path / "tuned.toml"
        download.value.save_as(path)
        return path.read_text()

    before = scenario()
    si = shown()
    assert re.findall(r"\[(?:in|mil|lb\.in)(?:/s(?:\^\d)?)?\]| (?:in|mil|lb\.in)\b", si) == [], si
    assert page.locator(".distance-input input").input_value() == "0.4445"
    assert "distance [m] (paper: 0.4445 m)" in si and "track position [mm]" in si and "torque [N.m]" in si
    page.locator(".units-input button", has_text="inch").click()
    page.locator(".metric-1 .value", has_text="mil").wait_for(timeout=30_000)
    time.sleep(1.0)
    inch = shown()
    assert _vibration(page) == "9.82 mil", "0.2494 mm, as robotrack run prints it: 0.2494 mm (9.82 mil)"
    assert page.locator(".distance-input input").input_value() == "17.5"
    assert "max jerk [in/s^3] (paper: 20000 in/s^3)" in inch
    assert "track position [in]" in inch and "error [mil]" in inch and "torque [lb.in]" in inch
    assert re.findall(r"\[(?:m|mm|N\.m)(?:/s(?:\^\d)?)?\]| (?:m|mm|N\.m)\b", inch) == [], inch
    assert page.locator(".status").inner_text() == status, "a switch of units runs nothing"
    page.locator(".units-input button", has_text="SI").click()
    page.locator(".metric-1 .value", has_text="mm").wait_for(timeout=30_000)
    assert _vibration(page) == "0.2494 mm" and page.locator(".distance-input input").input_value() == "0.4445"
    assert scenario() == before, "the settings, SI, are what they were: to the bit"


def test_two_tabs_keep_their_own_state(server, browser):
    url, _, _ = server
    first, second = _open(browser, url), _open(browser, url)
    _set(first, "kd-input", "1.92")
    _wait_for_change(first, "0.2494 mm")
    time.sleep(1.0)
    assert _vibration(second) == "0.2494 mm"
    assert second.locator(".kd-input input").input_value() == "0.96"


def test_ctrl_c_stops_the_server_with_the_status_of_every_command_stopped_by_ctrl_c(server, browser):
    """Issue 33, item 4: README (and docs/errors.md) say Ctrl-C exits 130; the server exited 0."""
    _, process, log = server
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=30) == 130, log.read_text()
    assert log.read_text().splitlines()[-1] == (
        "robotrack tune: interrupted (Ctrl-C): the server stopped (a page's settings and rows are its "
        "downloads: nothing else to keep)"
    )

"""The monitor the way a person uses it: a real headless Chromium (Debian's chromium and
chromedriver, driven by Selenium; nothing is downloaded) on the page of real processes —
``kuatro server --monitor`` with two ``kuatro client --sensor simulated`` — and of
``kuatro perform liminal --monitor``.

Set ``KUATRO_SCREENSHOT=PATH`` to keep the rehearsal's screenshot (docs/monitor.png is made so).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kuatro.calibration.file import load_calibration

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")

pytestmark = pytest.mark.slow

webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install -e '.[test]')")
if not CHROMIUM.exists() or not CHROMEDRIVER.exists():
    pytest.skip(
        "Debian's chromium and chromium-driver are not installed (apt-get install chromium chromium-driver)",
        allow_module_level=True,
    )

from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def browser(tmp_path):
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tmp_path / 'chromium'}",
        "--window-size=1400,1200",
    ):
        options.add_argument(arg)
    # An explicit driver: Selenium Manager never looks for (or downloads) one.
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()


class Processes:
    def __init__(self, cwd: Path) -> None:
        self.cwd = cwd
        self.running: list[subprocess.Popen] = []

    def start(self, *args: str) -> subprocess.Popen:
        log = open(self.cwd / f"{len(self.running)}-{args[0]}.log", "wb")
        p = subprocess.Popen(
            [sys.executable, "-m", "kuatro", *args], cwd=self.cwd, stdout=log, stderr=subprocess.STDOUT
        )
        self.running.append(p)
        return p

    def stop(self) -> None:
        for p in self.running:  # only the processes this test started, each by its own id
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.running:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def logs(self) -> str:
        return "\n".join(
            f"--- {f.name}\n{f.read_text(errors='replace')[-3000:]}" for f in sorted(self.cwd.glob("*.log"))
        )


@pytest.fixture
def processes(tmp_path):
    procs = Processes(tmp_path)
    yield procs
    procs.stop()


def wait_for(driver, condition, timeout: float, what: str, procs: Processes | None = None):
    try:
        return WebDriverWait(driver, timeout, poll_frequency=0.2).until(lambda d: condition(d))
    except Exception as e:
        logs = procs.logs() if procs else ""
        raise AssertionError(f"timed out waiting for {what}\n{logs}") from e


def read(driver, selector: str, attribute: str | None = None) -> str | None:
    """Text (or an attribute) of the first element matching ``selector``, read in one script:
    the page redraws its tables on every update, so element handles go stale."""
    return driver.execute_script(
        "const e = document.querySelector(arguments[0]); if (!e) return null;"
        "return arguments[1] ? e.getAttribute(arguments[1]) : e.textContent;",
        selector,
        attribute,
    )


def client_state(driver, client_id: str) -> str | None:
    return read(driver, f'#clients tr[data-client="{client_id}"]', "data-state")


def open_page(driver, url: str, procs: Processes) -> None:
    deadline = time.monotonic() + 20
    while True:
        try:
            driver.get(url)
            return
        except Exception:
            if time.monotonic() > deadline:
                raise AssertionError(f"the monitor at {url} never answered\n{procs.logs()}") from None
            time.sleep(0.3)


def test_two_clients_a_killed_one_and_calibration_in_the_browser(browser, processes, tmp_path):
    udp, http_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    processes.start("server", "--listen", f"127.0.0.1:{udp}", "--monitor", f"127.0.0.1:{http_port}")
    start = time.time() + 3.0  # both simulated sensors watch the same dancer from then on
    clients = [
        processes.start(
            "client",
            "--sensor",
            f"simulated:sensors=2,index={i},radius_m=2.5,start={start:.3f}",
            "--server",
            f"127.0.0.1:{udp}",
            "--seed",
            "4",
        )
        for i in range(2)
    ]
    open_page(browser, f"http://127.0.0.1:{http_port}/", processes)
    wait_for(
        browser,
        lambda d: client_state(d, "sim0") == "receiving" and client_state(d, "sim1") == "receiving",
        40,
        "both clients receiving",
        processes,
    )
    time.sleep(2.5)  # let the rates settle
    for cid in ("sim0", "sim1"):
        fps = float(read(browser, f'#clients tr[data-client="{cid}"] .fps'))
        assert 20.0 <= fps <= 40.0, f"{cid}: {fps} fps"
    assert read(browser, "#headline").startswith("2/2 sensors online")
    time.sleep(10)  # both sensors see the dancer for a while: data to calibrate from

    clients[1].kill()  # a client that crashes sends nothing more
    clients[1].wait()
    wait_for(browser, lambda d: client_state(d, "sim1") == "silent", 10, "sim1 silent", processes)
    assert client_state(browser, "sim0") == "receiving"
    assert read(browser, '#clients tr[data-client="sim1"] .light', "class") == "light state-silent"
    wait_for(browser, lambda d: client_state(d, "sim1") == "gone", 15, "sim1 gone", processes)
    assert read(browser, "#headline").startswith("1/2 sensors online")

    seconds = browser.find_element(By.ID, "calibrate-seconds")
    seconds.clear()
    seconds.send_keys("30")
    browser.find_element(By.ID, "calibrate").click()
    wait_for(
        browser, lambda d: d.find_element(By.ID, "accept").is_displayed(), 120, "a proposed calibration", processes
    )
    before_mm = float(read(browser, '#proposal tr[data-sensor="sim1"] .before').split()[0])
    after_mm = float(read(browser, '#proposal tr[data-sensor="sim1"] .after').split()[0])
    assert after_mm < before_mm  # uncalibrated sensors disagree by metres
    written = tmp_path / "calibration.yaml"
    assert not written.exists()
    browser.find_element(By.ID, "accept").click()
    wait_for(browser, lambda d: "calibration.yaml" in read(d, "#cal-saved"), 20, "the saved file", processes)
    cal = load_calibration(written)
    assert set(cal.sensors) == {"sim0", "sim1"}
    # shown: the residual of the new calibration in sim1's row, the proposal gone
    wait_for(
        browser,
        lambda d: read(d, '#clients tr[data-client="sim1"] .method') == "kabsch",
        10,
        "sim1 calibrated with kabsch",
        processes,
    )
    assert not browser.find_element(By.ID, "accept").is_displayed()
    assert not browser.find_element(By.ID, "timeline-panel").is_displayed()  # no performance, no timeline
    browser.save_screenshot(str(tmp_path / "server.png"))
    logs = browser.get_log("browser")
    assert not [e for e in logs if e["level"] == "SEVERE"], logs


def test_the_rehearsal_of_liminal_in_the_browser(browser, processes, tmp_path):
    http_port = free_port(socket.SOCK_STREAM)
    processes.start(
        "perform",
        "liminal",
        "--monitor",
        str(http_port),
        "--duration",
        "60",
        "--midi-file",
        str(tmp_path / "liminal.mid"),
    )
    open_page(browser, f"http://127.0.0.1:{http_port}/", processes)
    wait_for(
        browser,
        lambda d: read(d, "#headline").startswith("3/3 sensors online · 1 person"),
        40,
        "three sensors and the dancer",
        processes,
    )
    wait_for(
        browser,
        lambda d: len(d.find_elements(By.CSS_SELECTOR, "#triggers li:not(.dim)")) >= 2,
        40,
        "two triggers",
        processes,
    )
    assert read(browser, "#piece-title") == "Liminal Space"
    assert read(browser, "#piece-section").startswith("section ")
    for cid in ("sim0", "sim1", "sim2"):
        assert client_state(browser, cid) == "receiving"
    # the canvases drew something beyond the background: the dancer, the sensors, the zones
    for canvas in ("top", "front"):
        painted = browser.execute_script(
            "const c = document.getElementById(arguments[0]); const d = c.getContext('2d')"
            ".getImageData(0, 0, c.width, c.height).data; let n = 0;"
            "for (let i = 0; i < d.length; i += 4) if (d[i] > 200 && d[i + 1] > 200 && d[i + 2] > 200) n++; return n;",
            canvas,
        )  # white pixels: the fused skeleton
        assert painted > 50, f"{canvas}: {painted} white pixels"
    # the timeline: the plan's five sections, the one being played, the triggers with their tooltips
    wait_for(
        browser,
        lambda d: len(d.find_elements(By.CSS_SELECTOR, "#timeline line.trigger")) >= 2,
        10,
        "two triggers on the timeline",
        processes,
    )
    assert browser.find_element(By.ID, "timeline-panel").is_displayed()
    planned = browser.execute_script(
        "return [...document.querySelectorAll('#timeline g.planned-section')].map(g => g.dataset.section)"
    )
    assert planned == ["I. Threshold", "II. Memory", "III. Mirror", "IV. Chance", "V. Return"]
    assert read(browser, "#timeline g.played-section", "data-section") == "I. Threshold"
    tip = read(browser, "#timeline line.trigger title")
    assert tip and " s  I. Threshold: " in tip and " → " in tip
    assert browser.find_elements(By.CSS_SELECTOR, "#timeline rect.move"), "the dancer's planned moves"
    shot = tmp_path / "monitor.png"
    browser.save_screenshot(str(shot))
    if os.environ.get("KUATRO_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["KUATRO_SCREENSHOT"])
    logs = browser.get_log("browser")
    assert not [e for e in logs if e["level"] == "SEVERE"], logs


def test_people_are_numbered_left_to_right_on_the_page(browser, processes, tmp_path):
    """Issue 19: the headline gives the people's ids left to right as the audience sees them,
    as the terminal display does, and follows two dancers who change sides."""
    http_port = free_port(socket.SOCK_STREAM)
    sides = Path(__file__).with_name("sides_piece.py")
    processes.start(
        "perform", str(sides), "--monitor", str(http_port), "--duration", "20", "--midi-file", str(tmp_path / "s.mid")
    )
    open_page(browser, f"http://127.0.0.1:{http_port}/", processes)

    def shown(order: str):
        def check(d) -> bool:
            text = read(d, "#headline") or ""
            return (
                f"2 people tracked (left to right: {order})" in text
                and read(d, "#headline", "data-left-to-right") == order
            )

        return check

    wait_for(browser, shown("1 0"), 40, "dancer 1 on the audience's left", processes)
    wait_for(browser, shown("0 1"), 30, "dancer 0 on the audience's left once they crossed", processes)
    logs = browser.get_log("browser")
    assert not [e for e in logs if e["level"] == "SEVERE"], logs
